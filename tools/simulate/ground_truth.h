#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "daemon/align/rig_aligner.h"
#include "daemon/core/status.h"
#include "tools/simulate/ray_caster.h"

namespace alignd::sim {

// A plane in camera 0's frame: points X with normal·X = distance (normal a
// unit vector pointing away from the camera, distance > 0 for visible ground).
struct GroundPlane {
  cv::Vec3d normal{0.0, 0.0, 1.0};
  double distance = 80.0;
};

// The world ground (z = 0) seen from a rig pose, in camera 0's frame.
GroundPlane groundPlaneInCam0(const RigPose& pose);

// The disparity that aligns camera `camera` to camera 0 for `plane` at the
// centre of the rectified image, in the aligner's convention (camera i's
// principal point moves by shiftPerPixel(i)·d).
double trueDisparity(const RigAligner& aligner, const GroundPlane& plane, int camera = 1);

// One line of ground_truth.csv.
struct GroundTruthRow {
  int frame = 0;
  std::int64_t timestampNs = 0;
  double altitudeM = 0.0;
  double trueDisparityPx = 0.0;
  GroundPlane plane;
  // The rig pose (for scene masks): camera 0's world x, y and jitter angles.
  double xM = 0.0;
  double yM = 0.0;
  double rollDeg = 0.0;
  double pitchDeg = 0.0;
  double yawDeg = 0.0;
};

// Writes / reads ground_truth.csv (header line, then one row per frame):
//   frame,timestamp_ns,altitude_m,true_disparity_px,nx,ny,nz,d_m,x_m,y_m,roll_deg,pitch_deg,yaw_deg
Status writeGroundTruth(const std::string& path, const std::vector<GroundTruthRow>& rows);
Result<std::vector<GroundTruthRow>> readGroundTruth(const std::string& path);

}  // namespace alignd::sim
