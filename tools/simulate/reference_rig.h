#pragma once

#include <opencv2/core.hpp>

#include "daemon/align/calibration.h"

namespace alignd::sim {

// The reference two-camera rig of the synthetic flights: 1280x1024 mono
// sensors with 5.3 um pixels behind 50 mm lenses (f ~ 9434 px), camera 1
// 0.15 m to the right of camera 0 (T ~ (-0.15, 0, 0) in stereoCalibrate's
// convention), a relative rotation of a few tenths of a degree, focal lengths
// 0.3 % apart, principal points a few pixels off centre and mild distortion
// (about 2 px at the corners). A different image size scales the principal
// points and keeps the focal length, so a crop sees the same optics.
RigCalibration referenceRig(cv::Size imageSize = cv::Size(1280, 1024));

// Focal length of the reference lens in pixels (50 mm / 5.3 um).
inline constexpr double kReferenceFocalPx = 50.0 / 0.0053;

}  // namespace alignd::sim
