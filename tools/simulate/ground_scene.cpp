#include "tools/simulate/ground_scene.h"

#include <algorithm>
#include <cmath>
#include <random>

namespace alignd::sim {

namespace {

// Octave rotation: successive octaves are rotated against each other so the
// lattice axes do not show.
constexpr double kOctaveAngle = 0.61;
constexpr int kOctaves = 13;
// Amplitude per octave ~ lambda^exponent: 0 gives every octave the same
// contrast, so the centimetre octaves are as visible as the metre ones.
constexpr double kAmplitudeExponent = 0.0;

std::uint32_t hash2(std::int64_t x, std::int64_t y, std::uint32_t salt) {
  std::uint64_t h =
      static_cast<std::uint64_t>(x) * 0x9E3779B97F4A7C15ull ^
      (static_cast<std::uint64_t>(y) + 0x632BE59BD9B4E019ull) * 0xC2B2AE3D27D4EB4Full ^
      (static_cast<std::uint64_t>(salt) << 17);
  h ^= h >> 31;
  h *= 0xBF58476D1CE4E5B9ull;
  h ^= h >> 29;
  h *= 0x94D049BB133111EBull;
  h ^= h >> 32;
  return static_cast<std::uint32_t>(h);
}

double unitFromHash(std::uint32_t h) {
  return h * (1.0 / 4294967296.0);
}

double quintic(double t) {
  return t * t * t * (t * (t * 6.0 - 15.0) + 10.0);
}

double smoothstep(double e0, double e1, double x) {
  const double t = std::clamp((x - e0) / (e1 - e0), 0.0, 1.0);
  return t * t * (3.0 - 2.0 * t);
}

// 2-D gradient noise (Perlin style) on the unit lattice, range about [-0.7, 0.7].
double gradientNoise(double x, double y, std::uint32_t salt) {
  static constexpr double kGrad[16][2] = {
      {1.0, 0.0},  {0.9239, 0.3827},   {0.7071, 0.7071},   {0.3827, 0.9239},
      {0.0, 1.0},  {-0.3827, 0.9239},  {-0.7071, 0.7071},  {-0.9239, 0.3827},
      {-1.0, 0.0}, {-0.9239, -0.3827}, {-0.7071, -0.7071}, {-0.3827, -0.9239},
      {0.0, -1.0}, {0.3827, -0.9239},  {0.7071, -0.7071},  {0.9239, -0.3827}};
  const double fx = std::floor(x);
  const double fy = std::floor(y);
  const auto ix = static_cast<std::int64_t>(fx);
  const auto iy = static_cast<std::int64_t>(fy);
  const double dx = x - fx;
  const double dy = y - fy;
  auto corner = [&](std::int64_t cx, std::int64_t cy, double ox, double oy) {
    const auto* g = kGrad[hash2(ix + cx, iy + cy, salt) & 15u];
    return g[0] * ox + g[1] * oy;
  };
  const double n00 = corner(0, 0, dx, dy);
  const double n10 = corner(1, 0, dx - 1.0, dy);
  const double n01 = corner(0, 1, dx, dy - 1.0);
  const double n11 = corner(1, 1, dx - 1.0, dy - 1.0);
  const double u = quintic(dx);
  const double v = quintic(dy);
  return (n00 + u * (n10 - n00)) + v * ((n01 + u * (n11 - n01)) - (n00 + u * (n10 - n00)));
}

// Weight of a feature of wavelength `lambda` sampled every `spacing`: full
// above 4 samples per period, zero at the Nyquist limit (2 samples).
double bandLimit(double lambda, double spacing) {
  return smoothstep(2.0 * spacing, 4.0 * spacing, lambda);
}

}  // namespace

GroundScene::GroundScene(std::uint64_t seed, std::vector<Tree> trees)
    : seed_(seed),
      seed32_(static_cast<std::uint32_t>(seed ^ (seed >> 32)) * 2654435761u + 12345u),
      trees_(std::move(trees)) {}

std::vector<Tree> GroundScene::randomTrees(std::uint64_t seed, int count, cv::Rect2d area) {
  std::mt19937_64 rng(seed * 7919u + 17u);
  std::uniform_real_distribution<double> ux(area.x, area.x + area.width);
  std::uniform_real_distribution<double> uy(area.y, area.y + area.height);
  std::uniform_real_distribution<double> ur(2.0, 5.0);
  std::uniform_real_distribution<double> uh(10.0, 20.0);
  std::vector<Tree> trees;
  trees.reserve(static_cast<std::size_t>(std::max(count, 0)));
  for (int i = 0; i < count; ++i) {
    Tree tree;
    tree.centre = cv::Vec2d(ux(rng), uy(rng));
    tree.radius = ur(rng);
    tree.height = uh(rng);
    trees.push_back(tree);
  }
  return trees;
}

double GroundScene::fbm(double x, double y, double spacingM, int firstOctave, double minM,
                        double maxM, std::uint32_t salt) const {
  // Octaves from 51.2 m down to 1.25 cm. Amplitude falls slowly with
  // wavelength (lambda^0.15) so that even the centimetre octaves carry visible
  // contrast at pixel scale. The table is built once (thread-safe static).
  struct Octave {
    double lambda, invLambda, amplitude, c, s;
  };
  struct Table {
    Octave octaves[kOctaves];
    double invNorm[kOctaves];  // 1 / rms amplitude of the octaves from k on
  };
  static const Table table = [] {
    Table t{};
    for (int k = 0; k < kOctaves; ++k) {
      const double lambda = 51.2 / std::pow(2.0, k);
      t.octaves[k] = {lambda, 1.0 / lambda, std::pow(lambda / 51.2, kAmplitudeExponent),
                      std::cos(kOctaveAngle * k), std::sin(kOctaveAngle * k)};
    }
    for (int k = 0; k < kOctaves; ++k) {
      double norm = 0.0;
      for (int j = k; j < kOctaves; ++j) norm += t.octaves[j].amplitude * t.octaves[j].amplitude;
      t.invNorm[k] = 1.0 / std::sqrt(norm);
    }
    return t;
  }();
  // Normalised over all octaves of the surface (not only the visible ones):
  // brightness and contrast must not depend on range.
  const double scale = 2.0 * table.invNorm[firstOctave];
  double sum = 0.0;
  for (int k = firstOctave; k < kOctaves; ++k) {
    const Octave& o = table.octaves[k];
    if (o.lambda >= maxM) continue;
    if (o.lambda < minM) break;
    const double w = bandLimit(o.lambda, spacingM);
    if (w <= 0.0) break;  // every finer octave is faded out too
    const double u = (o.c * x - o.s * y) * o.invLambda;
    const double v = (o.s * x + o.c * y) * o.invLambda;
    sum += w * o.amplitude * gradientNoise(u, v, salt + static_cast<std::uint32_t>(k) * 101u);
  }
  return sum * scale;
}

namespace {
// Fields: a rotated grid of 40 m x 25 m plots, each with its own brightness
// and crop rows of its own direction and period.
constexpr double kFieldAngle = 0.35;
const double kFieldCos = std::cos(kFieldAngle);
const double kFieldSin = std::sin(kFieldAngle);
}  // namespace

std::uint32_t GroundScene::fieldCell(double x, double y, std::uint32_t salt) const {
  const double fu = (kFieldCos * x - kFieldSin * y) / 40.0;
  const double fv = (kFieldSin * x + kFieldCos * y) / 25.0;
  const auto cu = static_cast<std::int64_t>(std::floor(fu));
  const auto cv = static_cast<std::int64_t>(std::floor(fv));
  return hash2(cu, cv, seed32_ ^ salt);
}

double GroundScene::groundEdges(double x, double y) const {
  // The field boundaries are the only sharp edges: evaluated per sample.
  return (unitFromHash(fieldCell(x, y, 0xA5A5A5u)) - 0.5) * 0.24;
}

double GroundScene::groundSmooth(double x, double y, double spacingM) const {
  // Crop rows (0.3-0.9 m periods, tens of pixels at any altitude flown) and
  // paths (sinuous bands ~3 m wide where a very low-frequency noise crosses
  // zero, with ~1 m soft edges) are smooth across a pixel: once per pixel.
  const double rowAngle = unitFromHash(fieldCell(x, y, 0x5A5Au)) * CV_PI;
  const double rowPeriod = 0.3 + 0.6 * unitFromHash(fieldCell(x, y, 0x1234u));
  const double rowPhase = (std::cos(rowAngle) * x + std::sin(rowAngle) * y) / rowPeriod;
  const double rows = 0.025 * bandLimit(rowPeriod, spacingM) * std::sin(2.0 * CV_PI * rowPhase);
  const double pathNoise = gradientNoise(x / 300.0, y / 300.0, seed32_ ^ 0x777u);
  const double path = 0.18 * (1.0 - smoothstep(0.008, 0.012, std::abs(pathNoise)));
  return rows + path;
}

double GroundScene::albedoCoarse(int surface, double x, double y, double spacingM,
                                 double splitM) const {
  if (surface < 0) {
    return groundSmooth(x, y, spacingM) + 0.45 +
           0.22 * fbm(x, y, spacingM, 0, splitM, 1e30, seed32_);
  }
  // Canopy: bright in the near infrared, with leafy detail from 1.6 m down.
  return 0.72 + 0.22 * fbm(x, y, spacingM, 5, splitM, 1e30,
                           seed32_ ^ (0x9000u + static_cast<std::uint32_t>(surface)));
}

double GroundScene::albedoFine(int surface, double x, double y, double spacingM,
                               double splitM) const {
  if (surface < 0) return groundEdges(x, y) + 0.22 * fbm(x, y, spacingM, 0, 0.0, splitM, seed32_);
  return 0.22 * fbm(x, y, spacingM, 5, 0.0, splitM,
                    seed32_ ^ (0x9000u + static_cast<std::uint32_t>(surface)));
}

int GroundScene::intersect(const cv::Vec3d& origin, const cv::Vec3d& dir, double* t) const {
  int hit = -1;
  double best = dir[2] < 0.0 ? -origin[2] / dir[2] : 1e300;
  if (dir[2] < 0.0) {
    for (std::size_t i = 0; i < trees_.size(); ++i) {
      const Tree& tree = trees_[i];
      const double tt = (tree.height - origin[2]) / dir[2];
      if (tt <= 0.0 || tt >= best) continue;
      const double px = origin[0] + tt * dir[0] - tree.centre[0];
      const double py = origin[1] + tt * dir[1] - tree.centre[1];
      if (px * px + py * py <= tree.radius * tree.radius) {
        best = tt;
        hit = static_cast<int>(i);
      }
    }
  }
  *t = best;
  return hit;
}

Status GroundScene::save(const std::string& path) const {
  cv::FileStorage fs;
  try {
    if (!fs.open(path, cv::FileStorage::WRITE)) {
      return Status::error(path + ": cannot open for writing");
    }
    fs << "seed" << std::to_string(seed_);
    fs << "ground_plane_z_m" << 0.0;
    fs << "trees"
       << "[";
    for (const Tree& tree : trees_) {
      fs << "{"
         << "centre_x_m" << tree.centre[0] << "centre_y_m" << tree.centre[1] << "radius_m"
         << tree.radius << "height_m" << tree.height << "}";
    }
    fs << "]";
    fs.release();
  } catch (const cv::Exception& e) {
    return Status::error(path + ": " + e.what());
  }
  return Status::ok();
}

}  // namespace alignd::sim
