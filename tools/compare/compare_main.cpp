// alignd-compare: the method comparison. On a flight written by
// alignd-simulate (cam0/, cam1/, calibration.yml, ground_truth.csv) it runs,
// in one process on the same pairs, in flight order:
//   published  rectification with float maps (remap) then a separate shift
//   fixed      alignd's fused maps at one constant disparity
//   fixed-opencv  the same maps through cv::remap (with --remap fast, the
//              daemon's default kernel, for the other fused methods)
//   altitude   fused maps at f·B/Z from the true altitude
//   tracked    fused maps at the disparity the DisparityTracker measures
//   lk         goodFeaturesToTrack + pyramidal Lucas-Kanade + findHomography
//              (RANSAC) + warpPerspective
//   ecc        findTransformECC (homography, image pyramid) + warpPerspective
// and reports per method the time per pair (map building excluded, as
// published), SSIM over the whole image (as published) and over the valid
// overlap, and the end-point error against the ground truth: for a grid of
// output pixels, the distance in camera 1's image between the point the
// method pairs with camera 0's pixel and the point the ground really
// projects to (mean and 95th percentile). Ground is the plane of the
// ground truth: the error is that of the ground under trees too (a tree's
// own pixels are not scored as tree, so SSIM, not EPE, shows them).
//
// Where the simulator's scene is known (<data>/scene.yml, or per frame
// <data>/scenes.csv: frame,scene with the scene file relative to <data>),
// each pair also gets the SSIM over its ground pixels: the SSIM map of the
// overlap averaged over the output pixels whose reference pixel sees the
// ground (RayCaster::groundMask of camera 0) at a point camera 1 sees too
// (its groundMask at the point's true projection), and the fraction of the
// overlap they make up. Parallax of raised objects (a tree keeps its own
// disparity when the ground's is right) then stays out of that score, which
// is left to the alignment error on the ground.
//
// A flight is one continuous sequence (the tracker runs across it) or, with
// --independent-pairs, a set of unrelated pairs (the tracker acquires each
// pair on its own: it measures at the start disparity, rebuilds, and repeats
// until the estimate settles). An optional <data>/groups.csv (frame,group)
// names a group per frame (e.g. "80m-flat"); the tables are then also given
// per group.
//
// Writes <out>/pairs.csv, <out>/summary.csv, <out>/summary.md (the tables in
// Markdown), <out>/ssim_boxplot.png and
// false-colour overlays of each method's worst pair (by EPE).

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/video/tracking.hpp>

#include "daemon/align/calibration.h"
#include "daemon/align/disparity_tracker.h"
#include "daemon/align/quality.h"
#include "daemon/align/rig_aligner.h"
#include "tools/simulate/ground_scene.h"
#include "tools/simulate/ground_truth.h"
#include "tools/simulate/progress.h"
#include "tools/simulate/ray_caster.h"

namespace fs = std::filesystem;
using namespace alignd;

namespace {

using Clock = std::chrono::steady_clock;

int fail(const std::string& message) {
  std::fprintf(stderr, "alignd-compare: %s\n", message.c_str());
  return 1;
}

double msSince(Clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
}

struct PairResult {
  int frame = 0;
  std::string group;
  double timeMs = 0.0;
  double ssimWhole = 0.0;
  double ssimOverlap = 0.0;
  double ssimGround = std::nan("");      // over the overlap's ground pixels
  double groundFraction = std::nan("");  // of the overlap's pixels
  double epeMean = 0.0;
  double epeP95 = 0.0;
  double disparity = 0.0;  // in use (fused methods)
  bool ok = true;
};

// Where the ground really is in camera 1 for a camera-0 pixel.
class GroundTruthProjector {
 public:
  GroundTruthProjector(const RigCalibration& rig) : rig_(rig) {}
  // src0: pixels of camera 0's raw image. Returns camera 1's raw pixels.
  std::vector<cv::Point2d> project(const std::vector<cv::Point2d>& src0,
                                   const sim::GroundPlane& plane) const {
    std::vector<cv::Point2d> norm;
    cv::undistortPoints(src0, norm, cv::Mat(rig_.cameras[0].K), rig_.cameras[0].D);
    std::vector<cv::Point3d> world;
    for (const cv::Point2d& n : norm) {
      const cv::Vec3d ray(n.x, n.y, 1.0);
      const cv::Vec3d x = ray * (plane.distance / plane.normal.dot(ray));
      world.emplace_back(x[0], x[1], x[2]);
    }
    cv::Vec3d rvec;
    cv::Rodrigues(rig_.R[1], rvec);
    std::vector<cv::Point2d> out;
    cv::projectPoints(world, rvec, rig_.T[1], cv::Mat(rig_.cameras[1].K), rig_.cameras[1].D, out);
    return out;
  }

 private:
  RigCalibration rig_;
};

// Float maps of the rectification at disparity d (the same geometry as the
// fused maps, without their 1/32 px quantisation), for the EPE and for the
// published method.
struct FloatMaps {
  cv::Mat x[2], y[2];
};
FloatMaps floatMaps(const RigAligner& a, double d) {
  FloatMaps m;
  for (int i = 0; i < 2; ++i) {
    cv::Matx33d cam = a.newCamera(i);
    cam(0, 2) += d * a.shiftPerPixel(i)[0];
    cam(1, 2) += d * a.shiftPerPixel(i)[1];
    cv::initUndistortRectifyMap(cv::Mat(a.calibration().cameras[static_cast<std::size_t>(i)].K),
                                a.calibration().cameras[static_cast<std::size_t>(i)].D,
                                cv::Mat(a.rectRotation(i)), cv::Mat(cam), a.outputSize(), CV_32FC1,
                                m.x[i], m.y[i]);
  }
  return m;
}

void epeStats(const std::vector<double>& e, PairResult* r) {
  if (e.empty()) {
    r->epeMean = r->epeP95 = std::nan("");
    return;
  }
  std::vector<double> s = e;
  std::sort(s.begin(), s.end());
  double sum = 0.0;
  for (double v : s) sum += v;
  r->epeMean = sum / static_cast<double>(s.size());
  r->epeP95 =
      s[std::min(s.size() - 1, static_cast<std::size_t>(0.95 * static_cast<double>(s.size())))];
}

// EPE of a rectified-frame method: output pixel p pairs camera 0's source
// map0(p) with camera 1's map1(p).
void epeRectified(const FloatMaps& m, cv::Rect overlap, const GroundTruthProjector& gt,
                  const sim::GroundPlane& plane, PairResult* r) {
  std::vector<cv::Point2d> s0, s1;
  for (int y = overlap.y + 8; y < overlap.br().y; y += 16) {
    for (int x = overlap.x + 8; x < overlap.br().x; x += 16) {
      s0.emplace_back(m.x[0].at<float>(y, x), m.y[0].at<float>(y, x));
      s1.emplace_back(m.x[1].at<float>(y, x), m.y[1].at<float>(y, x));
    }
  }
  const std::vector<cv::Point2d> truth = gt.project(s0, plane);
  std::vector<double> e;
  for (std::size_t i = 0; i < truth.size(); ++i) e.push_back(cv::norm(s1[i] - truth[i]));
  epeStats(e, r);
}

// EPE of a homography method: out(p) = raw1(H^-1 p) in camera 0's frame.
void epeHomography(const cv::Mat& H, cv::Rect overlap, const GroundTruthProjector& gt,
                   const sim::GroundPlane& plane, PairResult* r) {
  std::vector<cv::Point2d> s0, s1;
  for (int y = overlap.y + 8; y < overlap.br().y; y += 16) {
    for (int x = overlap.x + 8; x < overlap.br().x; x += 16) s0.emplace_back(x, y);
  }
  cv::perspectiveTransform(s0, s1, H.inv());
  const std::vector<cv::Point2d> truth = gt.project(s0, plane);
  std::vector<double> e;
  for (std::size_t i = 0; i < truth.size(); ++i) e.push_back(cv::norm(s1[i] - truth[i]));
  epeStats(e, r);
}

// The rectangle inside the image where a homography-warped image is valid.
cv::Rect warpedOverlap(const cv::Mat& H, cv::Size size) {
  std::vector<cv::Point2d> c = {{0, 0},
                                {size.width - 1.0, 0},
                                {size.width - 1.0, size.height - 1.0},
                                {0, size.height - 1.0}},
                           w;
  cv::perspectiveTransform(c, w, H);
  const int x0 = static_cast<int>(std::ceil(std::max({w[0].x, w[3].x, 0.0})));
  const int x1 = static_cast<int>(std::floor(std::min({w[1].x, w[2].x, size.width - 1.0})));
  const int y0 = static_cast<int>(std::ceil(std::max({w[0].y, w[1].y, 0.0})));
  const int y1 = static_cast<int>(std::floor(std::min({w[2].y, w[3].y, size.height - 1.0})));
  if (x1 <= x0 || y1 <= y0) return {};
  return {x0, y0, x1 - x0 + 1, y1 - y0 + 1};
}

cv::Mat overlay(const cv::Mat& ref, const cv::Mat& other) {
  cv::Mat out;
  std::vector<cv::Mat> ch = {other, ref, other};  // B G R: reference green, other magenta
  cv::merge(ch, out);
  return out;
}

struct Stats {
  double min = std::nan(""), max = std::nan(""), mean = std::nan(""), median = std::nan(""),
         sd = std::nan("");
};
Stats stats(std::vector<double> v) {
  Stats s;
  v.erase(std::remove_if(v.begin(), v.end(), [](double x) { return !std::isfinite(x); }), v.end());
  if (v.empty()) return s;
  std::sort(v.begin(), v.end());
  s.min = v.front();
  s.max = v.back();
  double sum = 0.0;
  for (double x : v) sum += x;
  s.mean = sum / static_cast<double>(v.size());
  const std::size_t n = v.size();
  s.median = n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
  double sq = 0.0;
  for (double x : v) sq += (x - s.mean) * (x - s.mean);
  s.sd = n > 1 ? std::sqrt(sq / static_cast<double>(n - 1)) : 0.0;
  return s;
}

// A CSV of frame,<column> after a header line (groups.csv, scenes.csv).
Result<std::map<int, std::string>> readFrameColumn(const fs::path& path,
                                                   const std::string& column) {
  std::map<int, std::string> out;
  std::ifstream in(path);
  std::string line;
  int lineNo = 0;
  while (std::getline(in, line)) {
    ++lineNo;
    if (lineNo == 1 || line.empty()) continue;  // the header
    const auto comma = line.find(',');
    char* end = nullptr;
    const long f = std::strtol(line.c_str(), &end, 10);
    if (comma == std::string::npos || end != line.c_str() + comma || comma + 1 >= line.size()) {
      return Status::error(path.string() + ":" + std::to_string(lineNo) + ": expected frame," +
                           column);
    }
    out[static_cast<int>(f)] = line.substr(comma + 1);
  }
  return out;
}

// scene.yml as GroundScene::save writes it (seed, ground_plane_z_m, trees).
Result<sim::GroundScene> readScene(const fs::path& path) {
  cv::FileStorage fs;
  try {
    if (!fs.open(path.string(), cv::FileStorage::READ)) {
      return Status::error(path.string() + ": cannot open");
    }
    const cv::FileNode seedNode = fs["seed"];
    if (!seedNode.isString() && !seedNode.isInt()) {
      return Status::error(path.string() + ": field 'seed' missing");
    }
    const std::string seedText =
        seedNode.isString() ? seedNode.string() : std::to_string(static_cast<int>(seedNode));
    char* end = nullptr;
    const unsigned long long seed = std::strtoull(seedText.c_str(), &end, 10);
    if (seedText.empty() || *end != '\0') {
      return Status::error(path.string() + ": field 'seed': not a number");
    }
    if (const cv::FileNode z = fs["ground_plane_z_m"];
        !z.empty() && static_cast<double>(z) != 0.0) {
      return Status::error(path.string() + ": field 'ground_plane_z_m': only 0 is supported");
    }
    std::vector<sim::Tree> trees;
    const cv::FileNode list = fs["trees"];
    if (!list.empty() && !list.isSeq()) {
      return Status::error(path.string() + ": field 'trees': not a list");
    }
    for (const cv::FileNode& t : list) {
      for (const char* key : {"centre_x_m", "centre_y_m", "radius_m", "height_m"}) {
        if (!t[key].isReal() && !t[key].isInt()) {
          return Status::error(path.string() + ": trees[" + std::to_string(trees.size()) +
                               "]: field '" + key + "' missing");
        }
      }
      sim::Tree tree;
      tree.centre =
          cv::Vec2d(static_cast<double>(t["centre_x_m"]), static_cast<double>(t["centre_y_m"]));
      tree.radius = static_cast<double>(t["radius_m"]);
      tree.height = static_cast<double>(t["height_m"]);
      trees.push_back(tree);
    }
    return sim::GroundScene(seed, std::move(trees));
  } catch (const cv::Exception& e) {
    return Status::error(path.string() + ": " + e.what());
  }
}

// 255 at camera 0's raw pixels that see the ground at a point camera 1 also
// sees (the simulator's ground masks of both cameras, camera 1's read at the
// point's true projection), else 0.
cv::Mat groundInBothCameras(const sim::RayCaster& caster, const sim::RigPose& pose,
                            const sim::GroundScene& scene, const GroundTruthProjector& gt,
                            const sim::GroundPlane& plane) {
  cv::Mat ground = caster.groundMask(0, pose, scene);
  const cv::Mat mask1 = caster.groundMask(1, pose, scene);
  if (cv::countNonZero(mask1) == static_cast<int>(mask1.total())) return ground;
  std::vector<cv::Point2d> src0;
  for (int y = 0; y < ground.rows; ++y) {
    const auto* g = ground.ptr<std::uint8_t>(y);
    for (int x = 0; x < ground.cols; ++x) {
      if (g[x] != 0) src0.emplace_back(x, y);
    }
  }
  if (src0.empty()) return ground;
  const std::vector<cv::Point2d> src1 = gt.project(src0, plane);
  for (std::size_t i = 0; i < src0.size(); ++i) {
    const int u = static_cast<int>(std::lround(src1[i].x));
    const int v = static_cast<int>(std::lround(src1[i].y));
    const bool seen =
        u >= 0 && v >= 0 && u < mask1.cols && v < mask1.rows && mask1.at<std::uint8_t>(v, u) != 0;
    if (!seen)
      ground.at<std::uint8_t>(static_cast<int>(src0[i].y), static_cast<int>(src0[i].x)) = 0;
  }
  return ground;
}

cv::Mat boxPlot(const std::vector<std::string>& names,
                const std::vector<std::vector<double>>& values) {
  const int w = 120 * static_cast<int>(names.size()) + 80, h = 480, top = 30, bottom = 420;
  cv::Mat img(h, w, CV_8UC3, cv::Scalar(255, 255, 255));
  double lo = 1.0, hi = 0.0;
  for (const auto& v : values) {
    for (double x : v) {
      if (std::isfinite(x)) {
        lo = std::min(lo, x);
        hi = std::max(hi, x);
      }
    }
  }
  lo = std::floor(lo * 50.0) / 50.0;
  hi = std::ceil(hi * 50.0) / 50.0;
  if (hi <= lo) hi = lo + 0.02;
  auto yOf = [&](double v) {
    return static_cast<int>(bottom - (v - lo) / (hi - lo) * (bottom - top));
  };
  for (double t = lo; t <= hi + 1e-9; t += (hi - lo) / 5.0) {
    cv::line(img, {60, yOf(t)}, {w - 10, yOf(t)}, cv::Scalar(220, 220, 220));
    char buf[16];
    std::snprintf(buf, sizeof buf, "%.3f", t);
    cv::putText(img, buf, {2, yOf(t) + 4}, cv::FONT_HERSHEY_PLAIN, 0.9, cv::Scalar(0, 0, 0));
  }
  for (std::size_t i = 0; i < names.size(); ++i) {
    std::vector<double> v = values[i];
    v.erase(std::remove_if(v.begin(), v.end(), [](double x) { return !std::isfinite(x); }),
            v.end());
    const int cx = 100 + 120 * static_cast<int>(i);
    cv::putText(img, names[i], {cx - 35, h - 30}, cv::FONT_HERSHEY_SIMPLEX, 0.5,
                cv::Scalar(0, 0, 0));
    if (v.empty()) continue;
    std::sort(v.begin(), v.end());
    auto q = [&](double p) {
      return v[static_cast<std::size_t>(p * static_cast<double>(v.size() - 1))];
    };
    cv::line(img, {cx, yOf(v.front())}, {cx, yOf(v.back())}, cv::Scalar(0, 0, 0));
    cv::rectangle(img, cv::Point(cx - 30, yOf(q(0.75))), cv::Point(cx + 30, yOf(q(0.25))),
                  cv::Scalar(200, 140, 60), cv::FILLED);
    cv::line(img, {cx - 30, yOf(q(0.5))}, {cx + 30, yOf(q(0.5))}, cv::Scalar(0, 0, 255), 2);
  }
  cv::putText(img, "SSIM over the valid overlap", {60, 20}, cv::FONT_HERSHEY_SIMPLEX, 0.5,
              cv::Scalar(0, 0, 0));
  return img;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"Compares alignment methods on a simulated flight with ground truth"};
  std::string dataDir, outDir;
  double fixedDisparity = std::nan("");
  int lkFeatures = 1000;
  int eccLevels = 3;
  bool skipEcc = false;
  bool independentPairs = false;
  double startDisparity = std::nan("");
  std::string kernel = "fast";
  app.add_option("--data", dataDir, "flight directory written by alignd-simulate")->required();
  app.add_option("--out", outDir, "directory for the tables, plot and overlays")->required();
  app.add_option(
      "--fixed-disparity", fixedDisparity,
      "disparity of the fixed and published methods (default: the first frame's true one)");
  app.add_option("--lk-features", lkFeatures, "corners for Lucas-Kanade")
      ->check(CLI::Range(10, 100000));
  app.add_option("--ecc-levels", eccLevels, "pyramid levels for ECC")->check(CLI::Range(1, 6));
  app.add_flag("--skip-ecc", skipEcc, "leave out the (slow) ECC method");
  app.add_flag("--independent-pairs", independentPairs,
               "the frames are unrelated pairs: the tracker acquires each one afresh");
  app.add_option("--start-disparity", startDisparity,
                 "disparity the tracked method starts from (default: --fixed-disparity)");
  app.add_option("--remap", kernel,
                 "remap kernel of the fixed, altitude and tracked methods, as alignd's "
                 "align.remap (fixed-opencv is always cv::remap)")
      ->check(CLI::IsMember({"fast", "opencv"}));
  CLI11_PARSE(app, argc, argv);

  const fs::path data(dataDir), out(outDir);
  Result<RigCalibration> rig = loadCalibration((data / "calibration.yml").string());
  if (!rig) return fail(rig.message());
  Result<std::vector<sim::GroundTruthRow>> truth =
      sim::readGroundTruth((data / "ground_truth.csv").string());
  if (!truth) return fail(truth.message());
  if (truth->empty()) return fail((data / "ground_truth.csv").string() + ": no frames");
  Result<RigAligner> aligner = RigAligner::create(rig.value());
  if (!aligner) return fail(aligner.message());
  std::error_code ec;
  fs::create_directories(out, ec);
  if (ec) return fail(out.string() + ": " + ec.message());
  const cv::Size size = aligner->outputSize();
  const GroundTruthProjector gt(rig.value());
  if (!std::isfinite(fixedDisparity)) fixedDisparity = truth->front().trueDisparityPx;
  if (!std::isfinite(startDisparity)) startDisparity = fixedDisparity;
  std::map<int, std::string> groups;
  if (const fs::path gp = data / "groups.csv"; fs::exists(gp)) {
    Result<std::map<int, std::string>> read = readFrameColumn(gp, "group");
    if (!read) return fail(read.message());
    groups = std::move(read).value();
  }

  // The scene of each frame, for the ground masks: per frame from
  // scenes.csv, else one scene.yml for all; without either no ground SSIM.
  std::map<std::string, sim::GroundScene> sceneFiles;
  std::map<int, const sim::GroundScene*> frameScenes;
  const sim::GroundScene* flightScene = nullptr;
  auto sceneAt = [&](const std::string& file) -> Result<const sim::GroundScene*> {
    if (auto it = sceneFiles.find(file); it != sceneFiles.end()) return &it->second;
    Result<sim::GroundScene> scene = readScene(data / file);
    if (!scene) return Status::error(scene.message());
    return &sceneFiles.emplace(file, std::move(scene).value()).first->second;
  };
  if (const fs::path sp = data / "scenes.csv"; fs::exists(sp)) {
    Result<std::map<int, std::string>> read = readFrameColumn(sp, "scene");
    if (!read) return fail(read.message());
    for (const auto& [f, file] : read.value()) {
      Result<const sim::GroundScene*> scene = sceneAt(file);
      if (!scene)
        return fail(sp.string() + ": frame " + std::to_string(f) + ": " + scene.message());
      frameScenes[f] = scene.value();
    }
  } else if (fs::exists(data / "scene.yml")) {
    Result<const sim::GroundScene*> scene = sceneAt("scene.yml");
    if (!scene) return fail(scene.message());
    flightScene = scene.value();
  }
  std::unique_ptr<sim::RayCaster> caster;
  if (flightScene != nullptr || !frameScenes.empty()) {
    caster = std::make_unique<sim::RayCaster>(rig.value(), 1);
  }

  std::vector<std::string> methods = {"published", "fixed", "altitude", "tracked", "lk"};
  if (kernel != "opencv") methods.insert(methods.begin() + 2, "fixed-opencv");
  if (!skipEcc) methods.push_back("ecc");
  std::map<std::string, std::vector<PairResult>> results;
  std::map<std::string, std::pair<double, cv::Mat>> worst;  // EPE, overlay

  // Maps (built outside the timed sections), through the kernel alignd runs.
  std::string kernelError;
  auto buildMaps = [&](double disparityPx) {
    std::unique_ptr<MapSet> maps = aligner->buildMaps(disparityPx);
    for (FusedRectifyMap& m : maps->maps) {
      if (Status st = m.useRemapper(kernel, CV_8UC1); !st && kernelError.empty()) {
        kernelError = st.message();
      }
    }
    return maps;
  };
  std::unique_ptr<MapSet> fixedMaps = buildMaps(fixedDisparity);
  const std::unique_ptr<MapSet> fixedOpenCvMaps = aligner->buildMaps(fixedDisparity);
  const FloatMaps fixedFloat = floatMaps(aligner.value(), fixedDisparity);
  FloatMaps published = floatMaps(aligner.value(), 0.0);
  std::unique_ptr<MapSet> altitudeMaps;
  std::unique_ptr<MapSet> trackedMaps = buildMaps(startDisparity);
  if (!kernelError.empty()) return fail("--remap " + kernel + ": " + kernelError);
  TrackerOptions topt;
  topt.everyNFrames = 1;
  topt.focalBaselinePxM = aligner->disparityForAltitude(1.0);
  Result<DisparityTracker> tracker =
      DisparityTracker::create(topt, size, CV_8UC1, aligner->shiftPerPixel(1), startDisparity);
  if (!tracker) return fail(tracker.message());
  double trackerMs = 0.0;
  int trackerRuns = 0, rebuilds = 0;

  cv::Mat out0(size, CV_8UC1), out1(size, CV_8UC1), rect1(size, CV_8UC1);
  sim::ProgressLine progress;
  for (const sim::GroundTruthRow& row : truth.value()) {
    char name[32];
    std::snprintf(name, sizeof name, "%06d.png", row.frame);
    const cv::Mat raw0 = cv::imread((data / "cam0" / name).string(), cv::IMREAD_GRAYSCALE);
    const cv::Mat raw1 = cv::imread((data / "cam1" / name).string(), cv::IMREAD_GRAYSCALE);
    if (raw0.empty() || raw1.empty())
      return fail((data / "cam*" / name).string() + ": cannot read");
    if (raw0.size() != size || raw1.size() != size) return fail(std::string(name) + ": wrong size");

    // Camera 0's raw pixels on ground both cameras see (empty: scene unknown).
    cv::Mat ground0;
    const sim::GroundScene* scene = flightScene;
    if (auto it = frameScenes.find(row.frame); it != frameScenes.end()) scene = it->second;
    if (scene != nullptr) {
      const sim::RigPose pose =
          sim::RigPose::nadir(row.xM, row.yM, row.altitudeM, row.rollDeg, row.pitchDeg, row.yawDeg);
      ground0 = groundInBothCameras(*caster, pose, *scene, gt, row.plane);
    } else if (!frameScenes.empty()) {
      return fail((data / "scenes.csv").string() + ": no scene for frame " +
                  std::to_string(row.frame));
    }
    // The ground mask in a rectified method's output frame (reference map x0, y0).
    auto groundRectified = [&](const cv::Mat& x0, const cv::Mat& y0) {
      cv::Mat g;
      if (!ground0.empty()) {
        cv::remap(ground0, g, x0, y0, cv::INTER_NEAREST, cv::BORDER_CONSTANT, cv::Scalar(0));
      }
      return g;
    };

    // ground: the ground mask in the output frame of a and b (may be empty).
    auto record = [&](const std::string& method, PairResult r, const cv::Mat& a, const cv::Mat& b,
                      cv::Rect overlap, const cv::Mat& ground) {
      r.frame = row.frame;
      if (auto g = groups.find(row.frame); g != groups.end()) r.group = g->second;
      r.ssimWhole = ssim(a, b);
      r.ssimOverlap = overlap.area() > 0 ? ssim(a(overlap), b(overlap)) : std::nan("");
      if (!ground.empty() && overlap.area() > 0) {
        r.ssimGround = ssimMasked(a(overlap), b(overlap), ground(overlap));
        r.groundFraction = cv::countNonZero(ground(overlap)) / static_cast<double>(overlap.area());
      }
      auto& w = worst[method];
      if (std::isfinite(r.epeMean) && (w.second.empty() || r.epeMean > w.first)) {
        w = {r.epeMean, overlay(a, b)};
      }
      results[method].push_back(r);
    };

    // The methods run in an order rotated from pair to pair, so that none of
    // them is always the first to meet the freshly read pair (cold caches).
    std::vector<std::function<void()>> steps;
    // published: float-map rectification, then a separate translation.
    steps.emplace_back([&] {
      PairResult r;
      const auto t0 = Clock::now();
      cv::remap(raw0, out0, published.x[0], published.y[0], cv::INTER_LINEAR);
      cv::remap(raw1, rect1, published.x[1], published.y[1], cv::INTER_LINEAR);
      // dst(u) = src(u - d·shift): what moving the principal point does.
      const cv::Matx23d shift(1, 0, fixedDisparity * aligner->shiftPerPixel(1)[0], 0, 1,
                              fixedDisparity * aligner->shiftPerPixel(1)[1]);
      cv::warpAffine(rect1, out1, shift, size);
      r.timeMs = msSince(t0);
      r.disparity = fixedDisparity;
      epeRectified(fixedFloat, fixedMaps->validOverlap, gt, row.plane, &r);
      record("published", r, out0, out1, fixedMaps->validOverlap,
             groundRectified(published.x[0], published.y[0]));
    });
    auto fused = [&](const std::string& method, const MapSet& maps) {
      PairResult r;
      const auto t0 = Clock::now();
      maps.maps[0].apply(raw0, out0);
      maps.maps[1].apply(raw1, out1);
      r.timeMs = msSince(t0);
      r.disparity = maps.disparityPx;
      const FloatMaps fm = floatMaps(aligner.value(), maps.disparityPx);
      epeRectified(fm, maps.validOverlap, gt, row.plane, &r);
      record(method, r, out0, out1, maps.validOverlap, groundRectified(fm.x[0], fm.y[0]));
    };
    steps.emplace_back([&] { fused("fixed", *fixedMaps); });
    if (kernel != "opencv") steps.emplace_back([&] { fused("fixed-opencv", *fixedOpenCvMaps); });
    const double altD = aligner->disparityForAltitude(row.altitudeM);
    if (!altitudeMaps || std::abs(altitudeMaps->disparityPx - altD) > 1e-6) {
      altitudeMaps = buildMaps(altD);
    }
    steps.emplace_back([&] { fused("altitude", *altitudeMaps); });
    steps.emplace_back([&] {
      if (independentPairs) {
        // Acquisition on this pair alone: measure at the start disparity,
        // rebuild at the estimate, measure again, until it moves < 0.05 px.
        trackedMaps = buildMaps(startDisparity);
        for (int pass = 0; pass < 5; ++pass) {
          trackedMaps->maps[0].apply(raw0, out0);
          trackedMaps->maps[1].apply(raw1, out1);
          const auto t0 = Clock::now();
          const DisparityMeasurement m =
              tracker->measure(out0, out1, trackedMaps->validOverlap, trackedMaps->disparityPx);
          trackerMs += msSince(t0);
          ++trackerRuns;
          if (!m.valid || std::abs(m.residualPx) < 0.05) break;
          trackedMaps = buildMaps(m.disparityPx);  // off the timed path
          ++rebuilds;
        }
      }
      fused("tracked", *trackedMaps);
      if (!independentPairs) {
        // The tracker sees the tracked method's aligned pair (out0/out1 hold it).
        const auto t0 = Clock::now();
        const DisparityTracker::Update u = tracker->update(
            out0, out1, trackedMaps->validOverlap, trackedMaps->disparityPx, row.timestampNs);
        trackerMs += msSince(t0);
        ++trackerRuns;
        if (u.changed) {
          trackedMaps = buildMaps(u.newDisparityPx);  // off the timed path
          ++rebuilds;
        }
      }
    });
    // lk: corners + pyramidal Lucas-Kanade + RANSAC homography + warp.
    steps.emplace_back([&] {
      PairResult r;
      const auto t0 = Clock::now();
      std::vector<cv::Point2f> p0, p1;
      cv::goodFeaturesToTrack(raw0, p0, lkFeatures, 0.01, 8);
      std::vector<unsigned char> status;
      std::vector<float> err;
      cv::Mat H;
      if (p0.size() >= 8) {
        cv::calcOpticalFlowPyrLK(raw0, raw1, p0, p1, status, err, cv::Size(21, 21), 3);
        std::vector<cv::Point2f> a, b;
        for (std::size_t i = 0; i < p0.size(); ++i) {
          if (status[i]) {
            a.push_back(p0[i]);
            b.push_back(p1[i]);
          }
        }
        if (a.size() >= 8) H = cv::findHomography(b, a, cv::RANSAC, 3.0);
      }
      if (H.empty()) H = cv::Mat::eye(3, 3, CV_64F);
      cv::warpPerspective(raw1, out1, H, size);
      r.timeMs = msSince(t0);
      const cv::Rect ov = warpedOverlap(H, size);
      epeHomography(H, ov, gt, row.plane, &r);
      record("lk", r, raw0, out1, ov, ground0);
    });
    if (!skipEcc)
      steps.emplace_back([&] {
        PairResult r;
        const auto t0 = Clock::now();
        std::vector<cv::Mat> pyr0, pyr1;
        cv::buildPyramid(raw0, pyr0, eccLevels - 1);
        cv::buildPyramid(raw1, pyr1, eccLevels - 1);
        cv::Mat H = cv::Mat::eye(3, 3, CV_32F);
        const cv::Matx33f up(1, 1, 2, 1, 1, 2, 0.5f, 0.5f, 1);  // scale of H between levels
        bool ok = true;
        for (int l = eccLevels - 1; l >= 0; --l) {
          try {
            cv::findTransformECC(
                pyr0[static_cast<std::size_t>(l)], pyr1[static_cast<std::size_t>(l)], H,
                cv::MOTION_HOMOGRAPHY,
                cv::TermCriteria(cv::TermCriteria::COUNT + cv::TermCriteria::EPS, 50, 1e-5),
                cv::noArray(), 5);
          } catch (const cv::Exception&) {
            ok = false;
            break;
          }
          if (l > 0) H = H.mul(cv::Mat(up));
        }
        // ECC's H maps the reference's pixels into the other image.
        cv::warpPerspective(raw1, out1, H, size, cv::INTER_LINEAR | cv::WARP_INVERSE_MAP);
        r.timeMs = msSince(t0);
        r.ok = ok;
        cv::Mat Hd;
        H.convertTo(Hd, CV_64F);
        const cv::Mat fwd = Hd.inv();  // out(p) = raw1(Hd p): raw1 -> out is Hd^-1
        const cv::Rect ov = warpedOverlap(fwd, size);
        epeHomography(fwd, ov, gt, row.plane, &r);
        record("ecc", r, raw0, out1, ov, ground0);
      });
    for (std::size_t i = 0; i < steps.size(); ++i) {
      steps[(static_cast<std::size_t>(row.frame) + i) % steps.size()]();
    }
    progress.step(row.frame + 1, static_cast<int>(truth->size()), "frame %d/%zu", row.frame + 1,
                  truth->size());
  }
  progress.finish();

  std::ofstream pairs(out / "pairs.csv");
  pairs << "method,frame,group,time_ms,ssim_whole,ssim_overlap,epe_mean_px,epe_p95_px,"
           "disparity_px,ssim_ground,ground_fraction\n";
  for (const std::string& m : methods) {
    for (const PairResult& r : results[m]) {
      pairs << m << ',' << r.frame << ',' << r.group << ',' << r.timeMs << ',' << r.ssimWhole << ','
            << r.ssimOverlap << ',' << r.epeMean << ',' << r.epeP95 << ',' << r.disparity << ','
            << r.ssimGround << ',' << r.groundFraction << '\n';
    }
  }
  // Tables: every method over all pairs ("all"), then per group.
  std::vector<std::string> groupNames = {"all"};
  for (const auto& [frame, g] : groups) {
    if (std::find(groupNames.begin(), groupNames.end(), g) == groupNames.end()) {
      groupNames.push_back(g);
    }
  }
  const std::vector<std::string> quantities = {"time_ms",        "ssim_whole", "ssim_overlap",
                                               "epe_mean_px",    "epe_p95_px", "ssim_ground",
                                               "ground_fraction"};
  std::ofstream summary(out / "summary.csv");
  std::ofstream markdown(out / "summary.md");
  summary << "group,method,quantity,n,min,max,mean,median,sd\n";
  std::printf("%-10s %-14s %10s %10s %10s %10s %10s\n", "method", "quantity", "min", "max", "mean",
              "median", "sd");
  std::vector<std::vector<double>> boxes;
  for (const std::string& g : groupNames) {
    // quantity -> method -> stats, for the markdown tables.
    std::map<std::string, std::map<std::string, std::pair<Stats, std::size_t>>> table;
    for (const std::string& m : methods) {
      std::map<std::string, std::vector<double>> q;
      for (const PairResult& r : results[m]) {
        if (g != "all" && r.group != g) continue;
        q["time_ms"].push_back(r.timeMs);
        q["ssim_whole"].push_back(r.ssimWhole);
        q["ssim_overlap"].push_back(r.ssimOverlap);
        q["epe_mean_px"].push_back(r.epeMean);
        q["epe_p95_px"].push_back(r.epeP95);
        // Only pairs with a known scene (and ground in the overlap) count.
        if (std::isfinite(r.ssimGround)) q["ssim_ground"].push_back(r.ssimGround);
        if (std::isfinite(r.groundFraction)) q["ground_fraction"].push_back(r.groundFraction);
      }
      if (g == "all") boxes.push_back(q["ssim_overlap"]);
      for (const std::string& name : quantities) {
        const Stats st = stats(q[name]);
        table[name][m] = {st, q[name].size()};
        if (g == "all") {
          std::printf("%-10s %-14s %10.4f %10.4f %10.4f %10.4f %10.4f\n", m.c_str(), name.c_str(),
                      st.min, st.max, st.mean, st.median, st.sd);
        }
        summary << g << ',' << m << ',' << name << ',' << q[name].size() << ',' << st.min << ','
                << st.max << ',' << st.mean << ',' << st.median << ',' << st.sd << '\n';
      }
    }
    for (const std::string& name : quantities) {
      markdown
          << "\n"
          << name << " (" << g << ", " << table[name][methods.front()].second
          << " pairs)\n\n| method | min | max | mean | median | sd |\n| --- | ---: | ---: | ---: "
             "| ---: | ---: |\n";
      const int digits = name == "time_ms" ? 2 : (name.rfind("ssim", 0) == 0 ? 4 : 3);
      for (const std::string& m : methods) {
        const Stats& st = table[name][m].first;
        char line[256];
        std::snprintf(line, sizeof line, "| %s | %.*f | %.*f | %.*f | %.*f | %.*f |\n", m.c_str(),
                      digits, st.min, digits, st.max, digits, st.mean, digits, st.median, digits,
                      st.sd);
        markdown << line;
      }
    }
  }
  for (const std::string& m : methods) {
    if (!worst[m].second.empty()) {
      cv::imwrite((out / ("worst_" + m + ".png")).string(), worst[m].second);
    }
  }
  cv::imwrite((out / "ssim_boxplot.png").string(), boxPlot(methods, boxes));
  std::printf("tracker: %d runs, %.2f ms mean per run (off the frame path), %d map rebuilds\n",
              trackerRuns, trackerRuns ? trackerMs / trackerRuns : 0.0, rebuilds);
  pairs.close();
  summary.close();
  markdown.close();
  if (!pairs || !summary || !markdown) return fail(out.string() + ": writing the tables failed");
  std::printf("wrote %s/{pairs.csv,summary.csv,summary.md,ssim_boxplot.png,worst_*.png}\n",
              out.string().c_str());
  return 0;
}
