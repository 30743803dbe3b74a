#include "daemon/align/rig_aligner.h"

#include <algorithm>
#include <cmath>

#include <opencv2/calib3d.hpp>

#include "daemon/align/reference_geometry.h"

namespace alignd {

// Geometry (x_i = R_i·x_0 + T_i, R1 = stereoRectify's rotation of camera 0):
// a point p in camera 0's rectified frame is p - b_i in camera i's rectified
// frame (rotation R1·R_i^T), where b_i = -R1·R_i^T·T_i is camera i's centre in
// that frame. Camera 0 shows ground at depth Z at u_0 = f·p.x/Z + c_x. For
// camera i to show the same point at the same pixel, its new camera (f', c')
// must satisfy (u_0 - c'_x)/f' = (p.x - b_i.x)/(Z - b_i.z) for every u_0,
// which gives exactly
//   c'_x = c_x + f·b_i.x/Z = c_x + d·b_i.x/|b_1|   (likewise c'_y with b_i.y)
//   f'   = f·(Z - b_i.z)/Z = f - d·b_i.z/|b_1|
// with d = f·|b_1|/Z. Hence shiftPerPixel(i) = (b_i.x, b_i.y)/|b_1|, which is
// (+1, 0) for a camera 1 to the right of camera 0 (T = (-B, 0, 0)), and
// focalPerPixel(i) = -b_i.z/|b_1|. stereoRectify puts camera 1 on the x axis
// (b_1.z = 0), so the focal term only matters for a further camera that sits
// ahead of or behind the reference plane; it is still exact and free.
Result<RigAligner> RigAligner::create(const RigCalibration& calibration,
                                      const RectifyOptions& options) {
  if (Status s = validateCalibration(calibration); !s) return s;
  const std::string source = calibration.source.empty() ? "<memory>" : calibration.source;
  if (!std::isfinite(options.alpha) ||
      (options.alpha != -1.0 && (options.alpha < 0.0 || options.alpha > 1.0))) {
    return Status::error("rectify alpha must be -1 or in [0, 1], got " +
                         std::to_string(options.alpha));
  }
  const cv::Size size = calibration.imageSize;
  const CameraIntrinsics& c0 = calibration.cameras[0];
  const CameraIntrinsics& c1 = calibration.cameras[1];
  cv::Mat R1, R2, P1, P2, Q;
  try {
    cv::stereoRectify(cv::Mat(c0.K), c0.D, cv::Mat(c1.K), c1.D, size, cv::Mat(calibration.R[1]),
                      cv::Mat(calibration.T[1]), R1, R2, P1, P2, Q, cv::CALIB_ZERO_DISPARITY,
                      options.alpha, size);
  } catch (const cv::Exception& e) {
    return Status::error("calibration '" + source + "': stereo rectification failed (" + e.err +
                         ")");
  }
  if (!cv::checkRange(R1) || !cv::checkRange(P1)) {
    return Status::error("calibration '" + source + "': stereo rectification is degenerate");
  }

  RigAligner a;
  a.calibration_ = calibration;
  a.outputSize_ = size;  // rectified views have the cameras' size
  const cv::Matx33d rect0(R1.ptr<double>());
  const cv::Matx34d p1(P1.ptr<double>());
  a.focalPx_ = p1(0, 0);
  a.baseline_ = cv::norm(calibration.T[1]);
  // One new camera for every camera: same focal length and principal point
  // (CALIB_ZERO_DISPARITY makes P2's equal to P1's).
  const cv::Matx33d newCam(p1(0, 0), p1(0, 1), p1(0, 2), p1(1, 0), p1(1, 1), p1(1, 2), 0, 0, 1);
  for (int i = 0; i < calibration.cameraCount(); ++i) {
    const cv::Matx33d rect = rect0 * calibration.R[i].t();  // R2 = R1·R^T for camera 1
    const cv::Vec3d b = -(rect * calibration.T[i]);
    a.rectRotations_.push_back(rect);
    a.newCameras_.push_back(newCam);
    a.shiftPerPixel_.push_back(cv::Vec2d(b[0], b[1]) / a.baseline_);
    a.focalPerPixel_.push_back(i == 0 ? 0.0 : -b[2] / a.baseline_);
  }
  if (options.mode == AlignMode::kReference) {
    ReferenceGeometry::Options ro;
    ro.passthroughMaxPx = options.referencePassthroughMaxPx;
    auto geometry = ReferenceGeometry::create(calibration, rect0, a.focalPx_, a.baseline_, ro);
    if (!geometry) return geometry.status();
    a.reference_ = std::make_shared<const ReferenceGeometry>(std::move(geometry).value());
  }
  return a;
}

cv::Vec2d RigAligner::alignedShiftPerPixel(int i) const {
  return reference_ ? reference_->shiftPerPixel(i) : shiftPerPixel_[static_cast<std::size_t>(i)];
}

bool RigAligner::movesWithDisparity(int i) const {
  if (i <= 0 || i >= cameraCount()) return false;
  const auto k = static_cast<std::size_t>(i);
  return shiftPerPixel_[k] != cv::Vec2d(0.0, 0.0) || focalPerPixel_[k] != 0.0;
}

cv::Matx33d RigAligner::shiftedCamera(int i, double disparityPx) const {
  const auto k = static_cast<std::size_t>(i);
  cv::Matx33d cam = newCameras_[k];
  cam(0, 2) += disparityPx * shiftPerPixel_[k][0];
  cam(1, 2) += disparityPx * shiftPerPixel_[k][1];
  cam(0, 0) += disparityPx * focalPerPixel_[k];
  cam(1, 1) += disparityPx * focalPerPixel_[k];
  return cam;
}

SourceProbe RigAligner::sourceProbe(int i) const {
  if (reference_) return reference_->sourceProbe(i);
  return [this, i](const std::vector<cv::Point2d>& points) -> SourcePositions {
    return [this, i, points](double d, std::vector<cv::Point2d>& out) {
      // As cv::initUndistortRectifyMap: the ray (cam(d)·R)⁻¹·(u, v, 1)
      // through the camera's lens.
      const cv::Matx33d inv =
          (shiftedCamera(i, d) * rectRotations_[static_cast<std::size_t>(i)]).inv(cv::DECOMP_LU);
      std::vector<cv::Point3d> rays;
      rays.reserve(points.size());
      for (const cv::Point2d& p : points) {
        const cv::Vec3d r = inv * cv::Vec3d(p.x, p.y, 1.0);
        rays.emplace_back(r[0], r[1], r[2]);
      }
      const CameraIntrinsics& lens = calibration_.cameras[static_cast<std::size_t>(i)];
      static const cv::Vec3d kZero(0.0, 0.0, 0.0);
      try {
        cv::projectPoints(rays, kZero, kZero, cv::Mat(lens.K), lens.D, out);
      } catch (const cv::Exception&) {
        return false;
      }
      return true;
    };
  };
}

std::unique_ptr<MapSet> RigAligner::buildMaps(double disparityPx, bool withDerivative) const {
  if (!std::isfinite(disparityPx) || rectRotations_.empty()) return nullptr;
  std::unique_ptr<MapSet> set =
      reference_ ? reference_->buildMaps(disparityPx) : buildRectifiedMaps(disparityPx);
  if (!set || !withDerivative) return set;
  set->offsetRangePx = kMaxOffsetRangePx;
  for (int i = 0; i < cameraCount(); ++i) {
    if (!movesWithDisparity(i)) continue;
    DisparityDerivative d = measureDisparityDerivative(outputSize_, disparityPx, sourceProbe(i));
    if (d.dSrcDd.empty() ||
        !set->maps[static_cast<std::size_t>(i)].setDisparityDerivative(std::move(d.dSrcDd))) {
      set->offsetRangePx = 0.0;  // no offset: the maps are used as built
      return set;
    }
    set->offsetRangePx = std::min(set->offsetRangePx, d.rangePx);
  }
  return set;
}

std::unique_ptr<MapSet> RigAligner::buildRectifiedMaps(double disparityPx) const {
  auto set = std::make_unique<MapSet>();
  set->disparityPx = disparityPx;
  set->maps.reserve(rectRotations_.size());
  set->validOverlap = cv::Rect(cv::Point(0, 0), outputSize_);
  for (int i = 0; i < cameraCount(); ++i) {
    const cv::Matx33d cam = shiftedCamera(i, disparityPx);
    FusedRectifyMap map = FusedRectifyMap::build(calibration_.cameras[i], rectRotations_[i], cam,
                                                 outputSize_, calibration_.imageSize);
    if (map.empty()) return nullptr;
    set->validOverlap &= map.validRect();
    set->maps.push_back(std::move(map));
  }
  return set;
}

double RigAligner::disparityForAltitude(double altitudeM) const {
  return focalPx_ * baseline_ / altitudeM;
}

double RigAligner::altitudeForDisparity(double disparityPx) const {
  return focalPx_ * baseline_ / disparityPx;
}

}  // namespace alignd
