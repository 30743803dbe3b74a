#include "tools/simulate/ray_caster.h"

#include <algorithm>
#include <cmath>

#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

namespace alignd::sim {

namespace {

double degToRad(double deg) {
  return deg * CV_PI / 180.0;
}

// Background behind the chessboard: a mid-grey wall with mild texture.
double wallAlbedo(const cv::Vec3d& p) {
  const double s = std::sin(p[0] * 37.0) * std::sin(p[1] * 29.0);
  return 0.4 + 0.05 * s;
}

}  // namespace

RigPose RigPose::nadir(double x, double y, double altitudeM, double rollDeg, double pitchDeg,
                       double yawDeg) {
  const cv::Matx33d down(1, 0, 0, 0, -1, 0, 0, 0, -1);
  cv::Matx33d jitter;
  cv::Rodrigues(cv::Vec3d(degToRad(rollDeg), degToRad(pitchDeg), degToRad(yawDeg)), jitter);
  RigPose pose;
  pose.worldFromCam0 = down * jitter;
  pose.cam0Position = cv::Vec3d(x, y, altitudeM);
  return pose;
}

std::vector<cv::Vec3d> pixelRaysInCam0(const RigCalibration& rig, int camera,
                                       const std::vector<cv::Point2d>& pixels) {
  const auto c = static_cast<std::size_t>(camera);
  const CameraIntrinsics& in = rig.cameras[c];
  std::vector<cv::Point2d> normalised;
  // Iterate the inverse distortion to 1e-14 px: exact for any distortion
  // OpenCV's forward model converges on.
  const cv::TermCriteria exact(cv::TermCriteria::COUNT + cv::TermCriteria::EPS, 50, 1e-14);
  if (!pixels.empty()) {
    cv::undistortPoints(pixels, normalised, cv::Mat(in.K), in.D, cv::noArray(), cv::noArray(),
                        exact);
  }
  const cv::Matx33d toCam0 = rig.R[c].t();
  std::vector<cv::Vec3d> dirs(normalised.size());
  for (std::size_t i = 0; i < normalised.size(); ++i) {
    dirs[i] = toCam0 * cv::Vec3d(normalised[i].x, normalised[i].y, 1.0);
  }
  return dirs;
}

bool intersectPlane(const cv::Vec3d& centre, const cv::Vec3d& dir, const cv::Vec3d& normal,
                    double distance, cv::Vec3d* point) {
  const double denom = normal.dot(dir);
  if (!(std::abs(denom) > 1e-15)) return false;
  const double t = (distance - normal.dot(centre)) / denom;
  if (!(t > 0.0)) return false;
  *point = centre + t * dir;
  return true;
}

RayCaster::RayCaster(const RigCalibration& rig, int supersample)
    : rig_(rig), supersample_(std::max(1, supersample)) {
  const int w = rig.imageSize.width;
  const int h = rig.imageSize.height;
  // The pixel grid with a one-pixel border, for central differences.
  std::vector<cv::Point2d> grid;
  grid.reserve(static_cast<std::size_t>(w + 2) * static_cast<std::size_t>(h + 2));
  for (int v = -1; v <= h; ++v) {
    for (int u = -1; u <= w; ++u) grid.emplace_back(u, v);
  }
  cameras_.resize(static_cast<std::size_t>(rig.cameraCount()));
  for (int c = 0; c < rig.cameraCount(); ++c) {
    CameraRays& cam = cameras_[static_cast<std::size_t>(c)];
    const CameraIntrinsics& in = rig.cameras[static_cast<std::size_t>(c)];
    const cv::Matx33d& r = rig.R[static_cast<std::size_t>(c)];
    const cv::Vec3d& t = rig.T[static_cast<std::size_t>(c)];
    cam.centre = -(r.t() * t);
    cam.focalPx = 0.5 * (in.K(0, 0) + in.K(1, 1));
    const std::vector<cv::Vec3d> dirs = pixelRaysInCam0(rig, c, grid);
    cam.rays.resize(static_cast<std::size_t>(w) * static_cast<std::size_t>(h));
    const int stride = w + 2;
    for (int v = 0; v < h; ++v) {
      for (int u = 0; u < w; ++u) {
        const std::size_t g = static_cast<std::size_t>(v + 1) * stride + (u + 1);
        const cv::Vec3d d = dirs[g];
        const cv::Vec3d du = 0.5 * (dirs[g + 1] - dirs[g - 1]);
        const cv::Vec3d dv = 0.5 * (dirs[g + stride] - dirs[g - stride]);
        cv::Vec<float, 9>& out = cam.rays[static_cast<std::size_t>(v) * w + u];
        for (int k = 0; k < 3; ++k) {
          out[k] = static_cast<float>(d[k]);
          out[3 + k] = static_cast<float>(du[k]);
          out[6 + k] = static_cast<float>(dv[k]);
        }
      }
    }
  }
}

template <typename Scene>
cv::Mat RayCaster::cast(int camera, const cv::Matx33d& rotation, const cv::Vec3d& position,
                        const Scene& scene, const RenderSettings& settings,
                        std::uint64_t frameKey) const {
  const CameraRays& cam = cameras_[static_cast<std::size_t>(camera)];
  const int w = rig_.imageSize.width;
  const int h = rig_.imageSize.height;
  const int s = supersample_;
  const cv::Vec3d origin = rotation * cam.centre + position;
  // Distance between neighbouring sub-samples per unit of ray parameter and
  // ray length.
  const double spacingPerRange = 1.0 / (cam.focalPx * s);
  // Octaves longer than 16 sub-samples are smooth across a pixel: the box
  // average of the sub-samples equals their value at the pixel centre to
  // within ~2 %, so they are evaluated once per pixel.
  constexpr double kSplitSamples = 16.0;

  cv::Mat albedo(h, w, CV_32F);
  cv::parallel_for_(cv::Range(0, h), [&](const cv::Range& range) {
    for (int v = range.start; v < range.end; ++v) {
      float* row = albedo.ptr<float>(v);
      for (int u = 0; u < w; ++u) {
        const cv::Vec<float, 9>& r = cam.rays[static_cast<std::size_t>(v) * w + u];
        const cv::Vec3d d(r[0], r[1], r[2]);
        const cv::Vec3d du(r[3], r[4], r[5]);
        const cv::Vec3d dv(r[6], r[7], r[8]);
        const cv::Vec3d centreDir = rotation * d;
        double tc = 0.0;
        const int centreSurface = scene.hit(origin, centreDir, &tc);
        const double centreSpacing = spacingPerRange * cv::norm(centreDir) * tc;
        const double split = kSplitSamples * centreSpacing;
        const double centreCoarse =
            scene.coarse(centreSurface, origin + tc * centreDir, centreSpacing, split);
        double sum = 0.0;
        for (int j = 0; j < s; ++j) {
          const double ov = (j + 0.5) / s - 0.5;
          for (int i = 0; i < s; ++i) {
            const double ou = (i + 0.5) / s - 0.5;
            const cv::Vec3d dir = rotation * (d + ou * du + ov * dv);
            double t = 0.0;
            const int surface = scene.hit(origin, dir, &t);
            const cv::Vec3d p = origin + t * dir;
            const double spacing = spacingPerRange * cv::norm(dir) * t;
            const double coarse =
                surface == centreSurface ? centreCoarse : scene.coarse(surface, p, spacing, split);
            sum += GroundScene::clampAlbedo(coarse + scene.fine(surface, p, spacing, split));
          }
        }
        row[u] = static_cast<float>(sum / (s * s));
      }
    }
  });

  const double full = settings.bits == 16 ? 65535.0 : 255.0;
  CameraResponse response;
  if (static_cast<std::size_t>(camera) < settings.response.size()) {
    response = settings.response[static_cast<std::size_t>(camera)];
  }
  cv::Mat dn;
  albedo.convertTo(dn, CV_32F, response.gain * full, response.offsetDn8 * full / 255.0);
  if (settings.noiseSigmaDn > 0.0) {
    cv::RNG rng(settings.noiseSeed * 0x9E3779B97F4A7C15ull + frameKey * 1000003ull +
                static_cast<std::uint64_t>(camera) * 7919ull + 1ull);
    cv::Mat noise(dn.size(), CV_32F);
    rng.fill(noise, cv::RNG::NORMAL, 0.0, settings.noiseSigmaDn);
    dn += noise;
  }
  cv::Mat out;
  dn.convertTo(out, settings.bits == 16 ? CV_16U : CV_8U);  // rounds and saturates
  return out;
}

namespace {

// The ground scene as the ray caster sees it, restricted to the trees near
// the view (the per-ray loop over trees stays short).
struct GroundShader {
  const GroundScene& scene;
  GroundScene nearTrees;
  std::vector<int> nearIndex;

  int hit(const cv::Vec3d& o, const cv::Vec3d& dir, double* t) const {
    const int local = nearTrees.intersect(o, dir, t);
    return local < 0 ? -1 : nearIndex[static_cast<std::size_t>(local)];
  }
  double coarse(int surface, const cv::Vec3d& p, double spacing, double split) const {
    return scene.albedoCoarse(surface, p[0], p[1], spacing, split);
  }
  double fine(int surface, const cv::Vec3d& p, double spacing, double split) const {
    return scene.albedoFine(surface, p[0], p[1], spacing, split);
  }
};

// A chessboard plane in camera 0's frame in front of a textured wall.
struct ChessboardShader {
  BoardPose board;
  ChessboardSpec spec;
  cv::Vec3d normal;

  int hit(const cv::Vec3d& o, const cv::Vec3d& dir, double* t) const {
    const double denom = normal.dot(dir);
    if (std::abs(denom) > 1e-12) {
      *t = normal.dot(board.t - o) / denom;
      if (*t > 0.0) {
        const cv::Vec3d b = board.R.t() * (o + *t * dir - board.t);
        const double sq = spec.squareM;
        // Squares span [-sq, cols·sq] x [-sq, rows·sq]; one square of white margin.
        if (b[0] >= -2.0 * sq && b[0] <= (spec.cols + 1) * sq && b[1] >= -2.0 * sq &&
            b[1] <= (spec.rows + 1) * sq) {
          return 0;
        }
      }
    }
    *t = 8.0;  // the wall, 8 m away along the ray
    return 1;
  }
  double coarse(int, const cv::Vec3d&, double, double) const { return 0.0; }
  double fine(int surface, const cv::Vec3d& p, double, double) const {
    if (surface == 1) return wallAlbedo(p);
    const cv::Vec3d b = board.R.t() * (p - board.t);
    const double sq = spec.squareM;
    const bool inSquares =
        b[0] >= -sq && b[0] < spec.cols * sq && b[1] >= -sq && b[1] < spec.rows * sq;
    if (!inSquares) return 0.9;
    const auto ix = static_cast<long>(std::floor(b[0] / sq));
    const auto iy = static_cast<long>(std::floor(b[1] / sq));
    return ((ix + iy) & 1L) == 0 ? 0.08 : 0.9;
  }
};

// A textured plane in camera 0's frame in front of the same wall. Each ray
// sees the texture averaged over a square of the sample spacing around its
// hit point (a sensor integrates over its pixel), from the summed-area table
// of the texture with its white margin: bilinear interpolation of that table
// integrates the nearest-texel texture exactly, so the edges stay where the
// texture puts them.
struct TexturedBoardShader {
  BoardPose board;
  cv::Vec3d normal;
  double texelM;
  double marginM;    // around the texture, white
  int pad;           // texels of margin in `integral`
  cv::Mat integral;  // CV_64F, (rows + 2·pad + 1) x (cols + 2·pad + 1)
  double widthM;     // of the texture
  double heightM;

  int hit(const cv::Vec3d& o, const cv::Vec3d& dir, double* t) const {
    const double denom = normal.dot(dir);
    if (std::abs(denom) > 1e-12) {
      *t = normal.dot(board.t - o) / denom;
      if (*t > 0.0) {
        const cv::Vec3d b = board.R.t() * (o + *t * dir - board.t);
        if (b[0] >= -marginM && b[0] <= widthM + marginM && b[1] >= -marginM &&
            b[1] <= heightM + marginM) {
          return 0;
        }
      }
    }
    *t = 8.0;  // the wall, 8 m away along the ray
    return 1;
  }
  double coarse(int, const cv::Vec3d&, double, double) const { return 0.0; }
  // The integral of the padded texture over [0, u) x [0, v) (texels).
  double area(double u, double v) const {
    u = std::clamp(u, 0.0, integral.cols - 1.0);
    v = std::clamp(v, 0.0, integral.rows - 1.0);
    const int iu = std::min(static_cast<int>(u), integral.cols - 2);
    const int iv = std::min(static_cast<int>(v), integral.rows - 2);
    const double a = u - iu;
    const double b = v - iv;
    const double* r0 = integral.ptr<double>(iv);
    const double* r1 = integral.ptr<double>(iv + 1);
    return (1 - a) * (1 - b) * r0[iu] + a * (1 - b) * r0[iu + 1] + (1 - a) * b * r1[iu] +
           a * b * r1[iu + 1];
  }
  double fine(int surface, const cv::Vec3d& p, double spacing, double) const {
    if (surface == 1) return wallAlbedo(p);
    const cv::Vec3d b = board.R.t() * (p - board.t);
    const double u = b[0] / texelM + pad;
    const double v = b[1] / texelM + pad;
    const double half = std::max(0.5 * spacing / texelM, 1e-3);
    const double sum = area(u + half, v + half) - area(u - half, v + half) -
                       area(u + half, v - half) + area(u - half, v - half);
    return sum / (4.0 * half * half);
  }
};

}  // namespace

cv::Mat RayCaster::renderGround(int camera, const RigPose& pose, const GroundScene& scene,
                                const RenderSettings& settings, std::uint64_t frameKey) const {
  // Only the trees a ray of this camera can reach matter: a generous cone
  // around the view.
  const CameraRays& cam = cameras_[static_cast<std::size_t>(camera)];
  const cv::Vec3d origin = pose.worldFromCam0 * cam.centre + pose.cam0Position;
  const double halfDiag =
      0.5 * std::hypot(rig_.imageSize.width, rig_.imageSize.height) / cam.focalPx;
  const cv::Vec3d axis = pose.worldFromCam0 * cv::Vec3d(0, 0, 1);
  std::vector<Tree> near;
  std::vector<int> nearIndex;
  if (axis[2] < 0.0) {
    const double tGround = -origin[2] / axis[2];
    const cv::Vec3d foot = origin + tGround * axis;
    const double reach = origin[2] * (halfDiag * 1.5 + 0.05);
    for (std::size_t i = 0; i < scene.trees().size(); ++i) {
      const Tree& tree = scene.trees()[i];
      if (cv::norm(tree.centre - cv::Vec2d(foot[0], foot[1])) < reach + tree.radius) {
        near.push_back(tree);
        nearIndex.push_back(static_cast<int>(i));
      }
    }
  }
  const GroundShader shader{scene, GroundScene(scene.seed(), std::move(near)),
                            std::move(nearIndex)};
  return cast(camera, pose.worldFromCam0, pose.cam0Position, shader, settings, frameKey);
}

cv::Mat RayCaster::groundMask(int camera, const RigPose& pose, const GroundScene& scene) const {
  const CameraRays& cam = cameras_[static_cast<std::size_t>(camera)];
  const int w = rig_.imageSize.width;
  const int h = rig_.imageSize.height;
  const cv::Vec3d origin = pose.worldFromCam0 * cam.centre + pose.cam0Position;
  cv::Mat mask(h, w, CV_8U);
  cv::parallel_for_(cv::Range(0, h), [&](const cv::Range& range) {
    for (int v = range.start; v < range.end; ++v) {
      auto* row = mask.ptr<std::uint8_t>(v);
      for (int u = 0; u < w; ++u) {
        const cv::Vec<float, 9>& r = cam.rays[static_cast<std::size_t>(v) * w + u];
        double t = 0.0;
        const int hit =
            scene.intersect(origin, pose.worldFromCam0 * cv::Vec3d(r[0], r[1], r[2]), &t);
        row[u] = hit < 0 ? 255 : 0;
      }
    }
  });
  return mask;
}

cv::Mat RayCaster::renderChessboard(int camera, const BoardPose& board, const ChessboardSpec& spec,
                                    const RenderSettings& settings, std::uint64_t frameKey) const {
  const ChessboardShader shader{board, spec,
                                cv::Vec3d(board.R(0, 2), board.R(1, 2), board.R(2, 2))};
  return cast(camera, cv::Matx33d::eye(), cv::Vec3d(0, 0, 0), shader, settings, frameKey);
}

cv::Mat RayCaster::renderTexturedBoard(int camera, const BoardPose& board,
                                       const TexturedBoardSpec& spec,
                                       const RenderSettings& settings,
                                       std::uint64_t frameKey) const {
  CV_Assert(spec.albedo.type() == CV_32FC1 && !spec.albedo.empty() && spec.texelM > 0.0);
  // The margin in texels, and one more so that a footprint reaching past the
  // board's edge still averages white.
  const int pad = static_cast<int>(std::ceil(spec.marginM / spec.texelM)) + 1;
  cv::Mat padded;
  cv::copyMakeBorder(spec.albedo, padded, pad, pad, pad, pad, cv::BORDER_CONSTANT, cv::Scalar(0.9));
  cv::Mat integral;
  cv::integral(padded, integral, CV_64F);
  const TexturedBoardShader shader{board,
                                   cv::Vec3d(board.R(0, 2), board.R(1, 2), board.R(2, 2)),
                                   spec.texelM,
                                   spec.marginM,
                                   pad,
                                   integral,
                                   spec.albedo.cols * spec.texelM,
                                   spec.albedo.rows * spec.texelM};
  return cast(camera, cv::Matx33d::eye(), cv::Vec3d(0, 0, 0), shader, settings, frameKey);
}

}  // namespace alignd::sim
