#include "tools/simulate/reference_rig.h"

#include <cmath>

#include <opencv2/calib3d.hpp>

namespace alignd::sim {

namespace {

double degToRad(double deg) {
  return deg * CV_PI / 180.0;
}

CameraIntrinsics makeCamera(double fx, double fy, double cx, double cy, double k1, double k2,
                            double p1, double p2) {
  CameraIntrinsics cam;
  cam.K = cv::Matx33d(fx, 0, cx, 0, fy, cy, 0, 0, 1);
  cam.D = (cv::Mat_<double>(1, 5) << k1, k2, p1, p2, 0.0);
  return cam;
}

}  // namespace

RigCalibration referenceRig(cv::Size imageSize) {
  const double centreX = (imageSize.width - 1) * 0.5;
  const double centreY = (imageSize.height - 1) * 0.5;
  const double f = kReferenceFocalPx;

  RigCalibration rig;
  rig.imageSize = imageSize;
  rig.source = "reference rig (synthetic)";
  // Normalised corner radius is ~0.087: k1 = -0.35 moves the corners by ~2.2 px.
  rig.cameras.push_back(
      makeCamera(f * 0.9985, f * 0.9987, centreX + 3.2, centreY - 2.1, -0.35, 1.5, 2e-4, -1e-4));
  rig.cameras.push_back(makeCamera(f * 1.0015, f * 1.0016, centreX - 4.6, centreY + 3.8, -0.28, 0.9,
                                   -1.5e-4, 2.5e-4));

  cv::Matx33d rotation;
  cv::Rodrigues(cv::Vec3d(degToRad(0.3), degToRad(-0.2), degToRad(0.4)), rotation);
  // Camera 1's centre in camera 0's frame: 0.15 m to the right, a little off-axis.
  const cv::Vec3d centre1(0.15, 0.002, -0.001);
  rig.R = {cv::Matx33d::eye(), rotation};
  rig.T = {cv::Vec3d(0, 0, 0), -(rotation * centre1)};
  return rig;
}

}  // namespace alignd::sim
