#pragma once

#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "daemon/core/status.h"

namespace alignd {

// Intrinsics of one camera in OpenCV's pinhole + distortion model.
struct CameraIntrinsics {
  cv::Matx33d K = cv::Matx33d::eye();        // camera matrix (fx 0 cx; 0 fy cy; 0 0 1)
  cv::Mat D = cv::Mat::zeros(1, 5, CV_64F);  // 1xN CV_64F, N in {4,5,8,12,14}
};

// A calibrated rig of N >= 2 cameras of one image size. Camera 0 is the
// reference. For camera i >= 1, (R[i], T[i]) take a point from camera 0's frame
// to camera i's frame, x_i = R[i]·x_0 + T[i], as cv::stereoCalibrate returns
// them (T in the unit of the calibration board, normally metres). R[0] is the
// identity and T[0] zero.
//
// File form (OpenCV FileStorage, YAML or XML), as OpenCV's stereo_calib sample
// writes it, in one file or in its two files (intrinsics.yml + extrinsics.yml):
//   M1 D1 M2 D2 (or K1 D1 K2 D2), R, T, image_width + image_height (or imageSize)
// and for a third or further camera k (1-based): Mk Dk (or Kk Dk) and R_1k, T_1k.
// Extra keys (R1 R2 P1 P2 Q E F ...) are ignored: alignd computes its own.
struct RigCalibration {
  cv::Size imageSize;
  std::vector<CameraIntrinsics> cameras;
  std::vector<cv::Matx33d> R;
  std::vector<cv::Vec3d> T;
  std::string source;  // the file(s) it was read from, for messages and provenance

  int cameraCount() const { return static_cast<int>(cameras.size()); }
};

// Loads and validates a calibration. Errors name the file, the field and the
// reason, e.g. "calibration 'cal.yml': field 'M2': expected a 3x3 matrix, got 3x2".
// Never throws: unreadable, truncated or missing files are errors too.
// R may be a 3x3 matrix or a 3x1 Rodrigues vector; T 3x1 or 1x3; D 1xN or Nx1.
Result<RigCalibration> loadCalibration(const std::string& path);
// The same from the text of a one-file calibration (YAML beginning "%YAML", or
// XML); `name` stands for the file in messages.
Result<RigCalibration> parseCalibration(const std::string& text, const std::string& name);
// The two-file form of OpenCV's stereo_calib sample.
Result<RigCalibration> loadCalibration(const std::string& intrinsicsPath,
                                       const std::string& extrinsicsPath);
// Checks shapes, finiteness, positive focal lengths, principal points within
// a quarter of the image size of the image, rotations (orthonormal to 1e-4,
// det +1), a non-zero baseline between cameras 0 and 1, and the image size.
// Errors name fields as saveCalibration writes them.
Status validateCalibration(const RigCalibration& calibration);
// Writes the one-file form (image_width image_height M1 D1 M2 D2 R T, then
// M3 D3 R_13 T_13 ...), YAML or XML by the extension, through a temporary file
// renamed into place. Refuses a calibration that validateCalibration rejects.
Status saveCalibration(const RigCalibration& calibration, const std::string& path);

}  // namespace alignd
