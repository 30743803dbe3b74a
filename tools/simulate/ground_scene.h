#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "daemon/core/status.h"

namespace alignd::sim {

// A raised patch: a flat-topped vertical cylinder standing on the ground.
struct Tree {
  cv::Vec2d centre;  // world x, y (m)
  double radius = 3.0;
  double height = 15.0;
};

// The synthetic world: the ground plane z = 0 (world z points up) with a
// procedural albedo and optional trees. The albedo has detail at every scale
// from 1 cm to 50 m plus fields (with crop rows) and paths; it is band-limited
// by the caller's sample spacing so that octaves finer than a sample fade out
// instead of aliasing. Everything is a pure function of the seed.
//
// Thread safety: immutable after construction; every method may be called
// from any number of threads at once.
class GroundScene {
 public:
  explicit GroundScene(std::uint64_t seed, std::vector<Tree> trees = {});

  // Places `count` trees at random (from the seed) in the rectangle
  // [xMin, xMax] x [yMin, yMax], radius 2-5 m, height 10-20 m.
  static std::vector<Tree> randomTrees(std::uint64_t seed, int count, cv::Rect2d area);

  // Albedo in [0, 1] of surface `surface` (-1 ground, else a tree index) at
  // world (x, y), for a sample spacing of `spacingM` metres (detail finer than
  // ~2 samples is faded out).
  double albedo(int surface, double x, double y, double spacingM) const {
    return clampAlbedo(albedoCoarse(surface, x, y, spacingM, kNoSplit) +
                       albedoFine(surface, x, y, spacingM, kNoSplit));
  }
  // The same albedo split at wavelength `splitM`, for renderers that evaluate
  // the smooth part once per pixel and only the fine part per sub-sample:
  // albedo = clampAlbedo(albedoCoarse + albedoFine). The coarse part holds the
  // noise octaves longer than splitM; the fine part everything else.
  double albedoCoarse(int surface, double x, double y, double spacingM, double splitM) const;
  double albedoFine(int surface, double x, double y, double spacingM, double splitM) const;
  static double clampAlbedo(double a) { return a < 0.02 ? 0.02 : (a > 0.98 ? 0.98 : a); }
  static constexpr double kNoSplit = 1e30;

  // The first surface the ray origin + t·dir (world frame, t > 0) meets:
  // returns the tree index, or -1 for the ground; *t receives the parameter.
  // Only tree tops are modelled (the cameras look nearly straight down).
  int intersect(const cv::Vec3d& origin, const cv::Vec3d& dir, double* t) const;

  std::uint64_t seed() const { return seed_; }
  const std::vector<Tree>& trees() const { return trees_; }

  // scene.yml: seed and trees (centre, radius, height).
  Status save(const std::string& path) const;

 private:
  // Multi-octave gradient noise, roughly unit deviation, restricted to the
  // octaves with wavelength in [minM, maxM).
  double fbm(double x, double y, double spacingM, int firstOctave, double minM, double maxM,
             std::uint32_t salt) const;
  // The hash of the field plot (x, y) lies in, salted.
  std::uint32_t fieldCell(double x, double y, std::uint32_t salt) const;
  // Field brightness: sharp-edged, so part of the fine albedo (per sample).
  double groundEdges(double x, double y) const;
  // Crop rows and paths: smooth at pixel scale, so part of the coarse albedo.
  double groundSmooth(double x, double y, double spacingM) const;

  std::uint64_t seed_;
  std::uint32_t seed32_;
  std::vector<Tree> trees_;
};

}  // namespace alignd::sim
