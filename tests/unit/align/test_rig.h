#pragma once

// Synthetic rigs and temporary directories shared by the alignment tests.

#include <cstdlib>
#include <filesystem>
#include <string>

#include <gtest/gtest.h>
#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>

#include "daemon/align/calibration.h"

namespace alignd::test {

// A fresh directory under $TMPDIR, removed with everything in it.
class TempDir {
 public:
  TempDir() {
    std::string tmpl = (std::filesystem::temp_directory_path() / "alignd-align-XXXXXX").string();
    if (::mkdtemp(tmpl.data()) == nullptr) ADD_FAILURE() << "mkdtemp failed";
    path_ = tmpl;
  }
  ~TempDir() {
    std::error_code ec;
    std::filesystem::remove_all(path_, ec);
  }
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;
  std::string file(const std::string& name) const { return (path_ / name).string(); }

 private:
  std::filesystem::path path_;
};

inline cv::Matx33d rodrigues(double x, double y, double z) {
  cv::Matx33d r;
  cv::Rodrigues(cv::Vec3d(x, y, z), r);
  return r;
}

// Camera i's T from its rotation and its centre in camera 0's frame.
inline cv::Vec3d translationFor(const cv::Matx33d& R, const cv::Vec3d& centre) {
  return -(R * centre);
}

// A realistic nadir rig: camera 1 12 cm to the right of camera 0, slightly
// rotated, both with barrel distortion; optionally a camera 2 9 cm below
// camera 0 (image +y), which has a vertical baseline.
inline RigCalibration makeRig(int cameras = 2, cv::Size size = {640, 512}) {
  RigCalibration c;
  c.imageSize = size;
  c.source = "synthetic";
  CameraIntrinsics c0;
  c0.K = cv::Matx33d(800.0, 0.0, 322.5, 0.0, 805.0, 258.0, 0.0, 0.0, 1.0);
  c0.D = (cv::Mat_<double>(1, 5) << -0.12, 0.05, 0.0008, -0.0005, 0.0);
  CameraIntrinsics c1;
  c1.K = cv::Matx33d(812.0, 0.0, 317.0, 0.0, 810.0, 251.5, 0.0, 0.0, 1.0);
  c1.D = (cv::Mat_<double>(1, 5) << -0.10, 0.03, -0.0004, 0.0006, 0.001);
  c.cameras = {c0, c1};
  c.R = {cv::Matx33d::eye(), rodrigues(0.004, -0.006, 0.003)};
  c.T = {cv::Vec3d(0, 0, 0), translationFor(c.R[1], {0.12, 0.001, -0.002})};
  if (cameras >= 3) {
    CameraIntrinsics c2;
    c2.K = cv::Matx33d(795.0, 0.0, 325.0, 0.0, 798.0, 262.0, 0.0, 0.0, 1.0);
    c2.D = (cv::Mat_<double>(1, 4) << -0.08, 0.02, 0.0002, 0.0001);
    c.cameras.push_back(c2);
    c.R.push_back(rodrigues(-0.003, 0.002, 0.005));
    c.T.push_back(translationFor(c.R[2], {0.002, 0.09, 0.001}));
  }
  return c;
}

inline void expectSameRig(const RigCalibration& a, const RigCalibration& b, double tol = 1e-12) {
  ASSERT_EQ(a.cameraCount(), b.cameraCount());
  EXPECT_EQ(a.imageSize, b.imageSize);
  for (int i = 0; i < a.cameraCount(); ++i) {
    SCOPED_TRACE("camera " + std::to_string(i));
    EXPECT_LE(cv::norm(a.cameras[i].K, b.cameras[i].K, cv::NORM_INF), tol);
    ASSERT_EQ(a.cameras[i].D.size(), b.cameras[i].D.size());
    EXPECT_LE(cv::norm(a.cameras[i].D, b.cameras[i].D, cv::NORM_INF), tol);
    EXPECT_LE(cv::norm(a.R[i], b.R[i], cv::NORM_INF), tol);
    EXPECT_LE(cv::norm(a.T[i], b.T[i], cv::NORM_INF), tol);
  }
}

}  // namespace alignd::test
