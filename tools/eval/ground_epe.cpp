#include "tools/eval/ground_epe.h"

#include <algorithm>
#include <cmath>
#include <cstdint>

#include <opencv2/imgproc.hpp>

#include "daemon/align/reference_geometry.h"
#include "tools/simulate/ray_caster.h"

namespace alignd::eval {

namespace {

// The raw source position a fused map samples at output pixel (x, y): the
// integer part plus the 1/32 px fraction cv::remap's table interpolates with.
cv::Point2d sourceAt(const FusedRectifyMap& map, int x, int y) {
  if (map.isPassthrough()) return {static_cast<double>(x), static_cast<double>(y)};
  constexpr int kTab = cv::INTER_TAB_SIZE;
  const cv::Vec2s ixy = map.xy().at<cv::Vec2s>(y, x);
  const std::uint16_t f = map.fraction().at<std::uint16_t>(y, x);
  return {ixy[0] + static_cast<double>(f & (kTab - 1)) / kTab,
          ixy[1] + static_cast<double>(f >> cv::INTER_BITS) / kTab};
}

bool insideImage(const cv::Point2d& p, cv::Size s) {
  return p.x >= 0.0 && p.y >= 0.0 && p.x <= s.width - 1.0 && p.y <= s.height - 1.0;
}

}  // namespace

EpeStats summarise(std::vector<float> errors) {
  EpeStats s;
  s.samples = errors.size();
  if (errors.empty()) return s;
  double sum = 0.0;
  for (float e : errors) sum += e;
  s.mean = sum / static_cast<double>(errors.size());
  s.max = *std::max_element(errors.begin(), errors.end());
  const auto k =
      static_cast<std::size_t>(std::ceil(0.95 * static_cast<double>(errors.size())) - 1.0);
  std::nth_element(errors.begin(), errors.begin() + static_cast<std::ptrdiff_t>(k), errors.end());
  s.p95 = errors[k];
  return s;
}

EpeStats groundEndPointError(const RigCalibration& truth, const RigAligner& used,
                             const MapSet& maps, int camera, const sim::GroundPlane& plane,
                             cv::Rect region, int step, std::vector<float>* errors) {
  step = std::max(step, 1);
  const auto ci = static_cast<std::size_t>(camera);
  if (camera <= 0 || camera >= truth.cameraCount() || ci >= maps.maps.size() || maps.maps.empty()) {
    return {};
  }
  const FusedRectifyMap& ref = maps.maps[0];
  const FusedRectifyMap& other = maps.maps[ci];
  region &= cv::Rect(cv::Point(0, 0), ref.outputSize());

  std::vector<cv::Point> pixels;
  std::vector<cv::Point2d> src0, srci;
  for (int y = region.y; y < region.y + region.height; y += step) {
    for (int x = region.x; x < region.x + region.width; x += step) {
      const cv::Point2d a = sourceAt(ref, x, y);
      const cv::Point2d b = sourceAt(other, x, y);
      if (!insideImage(a, truth.imageSize) || !insideImage(b, truth.imageSize)) continue;
      pixels.emplace_back(x, y);
      src0.push_back(a);
      srci.push_back(b);
    }
  }
  const std::vector<cv::Vec3d> rays0 = sim::pixelRaysInCam0(truth, 0, src0);
  const std::vector<cv::Vec3d> raysi = sim::pixelRaysInCam0(truth, camera, srci);
  const cv::Vec3d centre0(0.0, 0.0, 0.0);
  const cv::Vec3d centrei = -(truth.R[ci].t() * truth.T[ci]);
  const cv::Matx33d project = used.newCamera(0) * used.rectRotation(0);

  std::vector<float> local;
  local.reserve(pixels.size());
  std::vector<cv::Point3d> ground0, groundi;  // reference geometry: projected below
  for (std::size_t k = 0; k < pixels.size(); ++k) {
    cv::Vec3d x0, xi;
    if (!sim::intersectPlane(centre0, rays0[k], plane.normal, plane.distance, &x0) ||
        !sim::intersectPlane(centrei, raysi[k], plane.normal, plane.distance, &xi)) {
      continue;
    }
    if (used.referenceGeometry() != nullptr) {
      ground0.emplace_back(x0[0], x0[1], x0[2]);
      groundi.emplace_back(xi[0], xi[1], xi[2]);
      continue;
    }
    const cv::Vec3d p0 = project * x0;
    const cv::Vec3d pi = project * xi;
    const double dx = p0[0] / p0[2] - pi[0] / pi[2];
    const double dy = p0[1] / p0[2] - pi[1] / pi[2];
    local.push_back(static_cast<float>(std::hypot(dx, dy)));
  }
  if (const ReferenceGeometry* g = used.referenceGeometry()) {
    // The output frame is the reference camera's own (its lens when passed
    // through, its pinhole K_0 when undistorted): measure in its pixels.
    const std::vector<cv::Point2d> p0 = g->projectToOutput(ground0);
    const std::vector<cv::Point2d> pi = g->projectToOutput(groundi);
    for (std::size_t k = 0; k < p0.size(); ++k) {
      local.push_back(static_cast<float>(cv::norm(p0[k] - pi[k])));
    }
  }
  if (errors != nullptr) errors->insert(errors->end(), local.begin(), local.end());
  return summarise(std::move(local));
}

}  // namespace alignd::eval
