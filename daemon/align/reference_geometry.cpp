#include "daemon/align/reference_geometry.h"

#include <algorithm>
#include <cmath>
#include <string>
#include <utility>

#include <opencv2/calib3d.hpp>
#include <opencv2/core/utility.hpp>
#include <opencv2/imgproc.hpp>

namespace alignd {
static_assert(RectifyOptions{}.referencePassthroughMaxPx == kReferencePassthroughMaxPx);

namespace {

// Where a ray that misses a camera (ground behind it) is sent: far outside
// every image, so that the fixed-point map reads border fill there.
constexpr float kOutside = -1000.0f;

// Numerical undistortion of the reference lens: stop when the ray reprojects
// within this many pixels of the raw pixel (OpenCV's iteration converges by a
// factor of about the relative distortion per step, so a few steps suffice).
const cv::TermCriteria kUndistortCriteria(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, 50,
                                          1e-6);

std::string num(double v) {
  return std::to_string(v);
}

// Projects points in a camera's frame (z > 0) through its lens to pixels.
void projectThroughLens(const std::vector<cv::Point3d>& points, const CameraIntrinsics& camera,
                        std::vector<cv::Point2d>* pixels) {
  static const cv::Vec3d kZero(0.0, 0.0, 0.0);
  cv::projectPoints(points, kZero, kZero, cv::Mat(camera.K), camera.D, *pixels);
}

}  // namespace

double undistortionDisplacementPx(const CameraIntrinsics& camera, cv::Size size) {
  if (size.width <= 0 || size.height <= 0) return -1.0;
  try {
    cv::Mat x, y;
    cv::initUndistortRectifyMap(cv::Mat(camera.K), camera.D, cv::noArray(), cv::Mat(camera.K), size,
                                CV_32FC1, x, y);
    double worst = 0.0;
    for (int r = 0; r < size.height; ++r) {
      const float* px = x.ptr<float>(r);
      const float* py = y.ptr<float>(r);
      for (int c = 0; c < size.width; ++c) {
        worst = std::max(worst, std::hypot(double{px[c]} - c, double{py[c]} - r));
      }
    }
    return worst;
  } catch (const cv::Exception&) {
    return -1.0;
  }
}

Result<ReferenceGeometry> ReferenceGeometry::create(const RigCalibration& calibration,
                                                    const cv::Matx33d& rectRotation0,
                                                    double focalPx, double baseline,
                                                    const Options& options) {
  if (Status s = validateCalibration(calibration); !s) return s;
  if (!std::isfinite(options.passthroughMaxPx) || options.passthroughMaxPx < 0.0) {
    return Status::error(
        "reference geometry: passthrough threshold must be a finite number of "
        "pixels >= 0, got " +
        num(options.passthroughMaxPx));
  }
  if (!std::isfinite(focalPx) || focalPx <= 0.0) {
    return Status::error("reference geometry: focal length must be positive, got " + num(focalPx));
  }
  if (!std::isfinite(baseline) || baseline <= 0.0) {
    return Status::error("reference geometry: baseline must be positive, got " + num(baseline));
  }
  const cv::Matx33d rtr = rectRotation0.t() * rectRotation0;
  if (!cv::checkRange(cv::Mat(rectRotation0)) ||
      cv::norm(cv::Mat(rtr), cv::Mat(cv::Matx33d::eye()), cv::NORM_INF) > 1e-6 ||
      cv::determinant(rectRotation0) < 0.0) {
    return Status::error("reference geometry: the rectifying rotation is not a rotation");
  }
  ReferenceGeometry g;
  g.calibration_ = calibration;
  g.normal_ = cv::Vec3d(rectRotation0(2, 0), rectRotation0(2, 1), rectRotation0(2, 2));
  g.dPerInverseZ_ = focalPx * baseline;
  const cv::Size size = calibration.imageSize;
  g.referenceDistortionPx_ = undistortionDisplacementPx(calibration.cameras[0], size);
  if (g.referenceDistortionPx_ < 0.0) {
    return Status::error("calibration '" + calibration.source +
                         "': field 'D1': the reference lens model cannot be inverted");
  }
  g.passthrough_ = g.referenceDistortionPx_ <= options.passthroughMaxPx;
  if (g.passthrough_) {
    // The exact ray of every raw reference pixel, once: buildMaps() then costs
    // a projection per pixel and no iteration.
    auto rays = std::make_shared<cv::Mat>(size, CV_32FC2);
    const CameraIntrinsics& c0 = calibration.cameras[0];
    cv::parallel_for_(cv::Range(0, size.height), [&](const cv::Range& rows) {
      std::vector<cv::Point2d> raw(static_cast<std::size_t>(size.width));
      std::vector<cv::Point2d> ray;
      for (int y = rows.start; y < rows.end; ++y) {
        for (int x = 0; x < size.width; ++x)
          raw[static_cast<std::size_t>(x)] = {double(x), double(y)};
        cv::undistortPoints(raw, ray, cv::Mat(c0.K), c0.D, cv::noArray(), cv::noArray(),
                            kUndistortCriteria);
        cv::Vec2f* out = rays->ptr<cv::Vec2f>(y);
        for (int x = 0; x < size.width; ++x) {
          const cv::Point2d& r = ray[static_cast<std::size_t>(x)];
          out[x] = cv::Vec2f(static_cast<float>(r.x), static_cast<float>(r.y));
        }
      }
    });
    g.rays_ = std::move(rays);
  }

  // The aligned image's step per pixel of disparity error, by central
  // differences at the image centre (the map is smooth at the pixel scale).
  const cv::Point2d centre((size.width - 1) * 0.5, (size.height - 1) * 0.5);
  g.shiftPerPixel_.assign(static_cast<std::size_t>(calibration.cameraCount()), cv::Vec2d(0, 0));
  for (int i = 1; i < calibration.cameraCount(); ++i) {
    cv::Point2d px, mx, py, my, pd, md;
    const bool ok = g.sourcePosition(i, centre + cv::Point2d(1, 0), 0.0, &px) &&
                    g.sourcePosition(i, centre - cv::Point2d(1, 0), 0.0, &mx) &&
                    g.sourcePosition(i, centre + cv::Point2d(0, 1), 0.0, &py) &&
                    g.sourcePosition(i, centre - cv::Point2d(0, 1), 0.0, &my) &&
                    g.sourcePosition(i, centre, 1.0, &pd) && g.sourcePosition(i, centre, -1.0, &md);
    if (!ok) {
      return Status::error("calibration '" + calibration.source + "': camera " +
                           std::to_string(i + 1) + " does not see the reference's view");
    }
    const cv::Matx22d jacobian((px.x - mx.x) / 2, (py.x - my.x) / 2, (px.y - mx.y) / 2,
                               (py.y - my.y) / 2);
    const cv::Vec2d perD((pd.x - md.x) / 2, (pd.y - md.y) / 2);
    if (std::fabs(cv::determinant(jacobian)) < 1e-12) {
      return Status::error("calibration '" + calibration.source + "': camera " +
                           std::to_string(i + 1) + " maps the reference's view degenerately");
    }
    g.shiftPerPixel_[static_cast<std::size_t>(i)] = -(jacobian.inv() * perD);
  }
  return g;
}

cv::Matx33d ReferenceGeometry::planeHomography(int camera, double disparityPx) const {
  if (camera == 0) return cv::Matx33d::eye();
  const auto i = static_cast<std::size_t>(camera);
  const cv::Vec3d& t = calibration_.T[i];
  const double s = disparityPx / dPerInverseZ_;  // 1/Z
  cv::Matx33d m = calibration_.R[i];
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) m(r, c) += t[r] * normal_[c] * s;
  }
  return m;
}

cv::Point2d ReferenceGeometry::rayAt(cv::Point2d output) const {
  const CameraIntrinsics& c0 = calibration_.cameras[0];
  if (passthrough_) {
    std::vector<cv::Point2d> raw{output}, ray;
    cv::undistortPoints(raw, ray, cv::Mat(c0.K), c0.D, cv::noArray(), cv::noArray(),
                        kUndistortCriteria);
    return ray[0];
  }
  const cv::Vec3d r = c0.K.inv() * cv::Vec3d(output.x, output.y, 1.0);
  return {r[0] / r[2], r[1] / r[2]};
}

bool ReferenceGeometry::sourcePosition(int camera, cv::Point2d output, double disparityPx,
                                       cv::Point2d* out) const {
  if (camera < 0 || camera >= cameraCount() || !std::isfinite(disparityPx)) return false;
  if (camera == 0 && passthrough_) {
    *out = output;
    return true;
  }
  const cv::Point2d ray = rayAt(output);
  const cv::Vec3d y = planeHomography(camera, disparityPx) * cv::Vec3d(ray.x, ray.y, 1.0);
  // Ground behind the reference (n·r <= 0 with a finite plane) or behind camera i.
  if (y[2] <= 1e-12 || (disparityPx > 0.0 && normal_.dot(cv::Vec3d(ray.x, ray.y, 1.0)) <= 0.0)) {
    return false;
  }
  std::vector<cv::Point2d> pixel;
  projectThroughLens({cv::Point3d(y[0], y[1], y[2])},
                     calibration_.cameras[static_cast<std::size_t>(camera)], &pixel);
  *out = pixel[0];
  return true;
}

SourceProbe ReferenceGeometry::sourceProbe(int camera) const {
  return [this, camera](const std::vector<cv::Point2d>& points) -> SourcePositions {
    if (camera < 0 || camera >= cameraCount()) return {};
    std::vector<cv::Point2d> rays;
    const CameraIntrinsics& c0 = calibration_.cameras[0];
    if (passthrough_) {
      cv::undistortPoints(points, rays, cv::Mat(c0.K), c0.D, cv::noArray(), cv::noArray(),
                          kUndistortCriteria);
    } else {
      const cv::Matx33d kInv = c0.K.inv();
      rays.reserve(points.size());
      for (const cv::Point2d& p : points) {
        const cv::Vec3d r = kInv * cv::Vec3d(p.x, p.y, 1.0);
        rays.emplace_back(r[0] / r[2], r[1] / r[2]);
      }
    }
    return [this, camera, rays = std::move(rays)](double d, std::vector<cv::Point2d>& out) {
      if (camera == 0 && passthrough_) return false;  // does not move with d
      const cv::Matx33d m = planeHomography(camera, d);
      std::vector<cv::Point3d> q;
      q.reserve(rays.size());
      for (const cv::Point2d& r : rays) {
        const cv::Vec3d y = m * cv::Vec3d(r.x, r.y, 1.0);
        if (y[2] <= 1e-12 || (d > 0.0 && normal_.dot(cv::Vec3d(r.x, r.y, 1.0)) <= 0.0)) {
          return false;
        }
        q.emplace_back(y[0], y[1], y[2]);
      }
      projectThroughLens(q, calibration_.cameras[static_cast<std::size_t>(camera)], &out);
      return true;
    };
  };
}

std::vector<cv::Point2d> ReferenceGeometry::projectToOutput(
    const std::vector<cv::Point3d>& points) const {
  const CameraIntrinsics& c0 = calibration_.cameras[0];
  std::vector<cv::Point2d> pixels;
  if (points.empty()) return pixels;
  if (passthrough_) {
    projectThroughLens(points, c0, &pixels);
    return pixels;
  }
  pixels.reserve(points.size());
  for (const cv::Point3d& p : points) {
    const cv::Vec3d q = c0.K * cv::Vec3d(p.x, p.y, p.z);
    pixels.emplace_back(q[0] / q[2], q[1] / q[2]);
  }
  return pixels;
}

cv::Mat ReferenceGeometry::buildOtherMap(int camera, double disparityPx) const {
  const cv::Size size = outputSize();
  const cv::Matx33d m = planeHomography(camera, disparityPx);
  const cv::Matx33d kInv = calibration_.cameras[0].K.inv();
  const CameraIntrinsics& lens = calibration_.cameras[static_cast<std::size_t>(camera)];
  const bool finitePlane = disparityPx > 0.0;
  cv::Mat map(size, CV_32FC2);
  cv::parallel_for_(cv::Range(0, size.height), [&](const cv::Range& rows) {
    const auto w = static_cast<std::size_t>(size.width);
    std::vector<cv::Point3d> points(w);
    std::vector<unsigned char> visible(w);
    std::vector<cv::Point2d> pixels;
    for (int y = rows.start; y < rows.end; ++y) {
      const cv::Vec2f* rays = passthrough_ ? rays_->ptr<cv::Vec2f>(y) : nullptr;
      for (int x = 0; x < size.width; ++x) {
        cv::Vec3d r;
        if (rays != nullptr) {
          r = cv::Vec3d(rays[x][0], rays[x][1], 1.0);
        } else {
          r = kInv * cv::Vec3d(x, y, 1.0);
          r /= r[2];
        }
        const cv::Vec3d q = m * r;
        const auto k = static_cast<std::size_t>(x);
        visible[k] = q[2] > 1e-12 && (!finitePlane || normal_.dot(r) > 0.0);
        points[k] = visible[k] ? cv::Point3d(q[0], q[1], q[2]) : cv::Point3d(0.0, 0.0, 1.0);
      }
      projectThroughLens(points, lens, &pixels);
      cv::Vec2f* out = map.ptr<cv::Vec2f>(y);
      for (int x = 0; x < size.width; ++x) {
        const auto k = static_cast<std::size_t>(x);
        out[x] = visible[k]
                     ? cv::Vec2f(static_cast<float>(pixels[k].x), static_cast<float>(pixels[k].y))
                     : cv::Vec2f(kOutside, kOutside);
      }
    }
  });
  return map;
}

std::unique_ptr<MapSet> ReferenceGeometry::buildMaps(double disparityPx) const {
  if (!std::isfinite(disparityPx) || calibration_.cameras.empty()) return nullptr;
  const cv::Size size = outputSize();
  auto set = std::make_unique<MapSet>();
  set->disparityPx = disparityPx;
  set->maps.reserve(calibration_.cameras.size());
  const CameraIntrinsics& c0 = calibration_.cameras[0];
  FusedRectifyMap reference =
      passthrough_ ? FusedRectifyMap::passthrough(size)
                   : FusedRectifyMap::build(c0, cv::Matx33d::eye(), c0.K, size, size);
  if (reference.empty()) return nullptr;
  set->validOverlap = reference.validRect();
  set->maps.push_back(std::move(reference));
  for (int i = 1; i < cameraCount(); ++i) {
    cv::Mat xy, fraction;
    try {
      // Float positions to OpenCV's 1/32 px fixed point (rounded to nearest).
      cv::convertMaps(buildOtherMap(i, disparityPx), cv::noArray(), xy, fraction, CV_16SC2);
    } catch (const cv::Exception&) {
      return nullptr;
    }
    FusedRectifyMap map = FusedRectifyMap::fromFixedPoint(std::move(xy), std::move(fraction), size);
    if (map.empty()) return nullptr;
    set->validOverlap &= map.validRect();
    set->maps.push_back(std::move(map));
  }
  return set;
}

}  // namespace alignd
