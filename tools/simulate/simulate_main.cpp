// alignd-simulate: renders a synthetic flight of the reference rig over a
// procedural ground with exact ground truth (calibration, per-frame ground
// plane and disparity), plus optional chessboard and ChArUco views for
// calibration tools.

#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <opencv2/core/utility.hpp>
#include <random>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>
#include <opencv2/aruco/charuco.hpp>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgcodecs.hpp>

#include "daemon/align/calibration.h"
#include "daemon/align/rig_aligner.h"
#include "tools/simulate/flight_plan.h"
#include "tools/simulate/ground_scene.h"
#include "tools/simulate/ground_truth.h"
#include "tools/simulate/progress.h"
#include "tools/simulate/ray_caster.h"
#include "tools/simulate/reference_rig.h"

namespace fs = std::filesystem;
using namespace alignd;
using namespace alignd::sim;

namespace {

int fail(const std::string& message) {
  std::fprintf(stderr, "alignd-simulate: %s\n", message.c_str());
  return 1;
}

std::string frameName(int i, int digits, const std::string& ext = "png") {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%0*d.%s", digits, i, ext.c_str());
  return buf;
}

bool writeImage(const fs::path& path, const cv::Mat& image) {
  // Fast PNG compression: these are scratch flights, not archives. A .pgm is
  // binary PGM (no compression, the cheapest to replay).
  if (path.extension() == ".pgm") return cv::imwrite(path.string(), image);
  return cv::imwrite(path.string(), image, {cv::IMWRITE_PNG_COMPRESSION, 1});
}

Status writeTimestamps(const fs::path& path, const std::vector<FlightFrame>& frames) {
  std::ofstream out(path);
  if (!out) return Status::error(path.string() + ": cannot open for writing");
  out << "frame,timestamp_ns\n";
  for (const FlightFrame& f : frames) out << f.frame << ',' << f.timestampNs << '\n';
  out.close();
  if (!out) return Status::error(path.string() + ": write failed");
  return Status::ok();
}

// The ChArUco target: 10 x 7 squares of 2 cm (the chessboard's footprint)
// with 1.5 cm DICT_4X4_50 markers, drawn by cv::aruco::CharucoBoard::draw at
// kTexelsPerSquare texels per square (square edges fall on texel edges, so
// the corners are exact) with a white margin of one square. Board frame: the
// origin at the top-left outer corner of the squares as drawn, x along the
// drawing's columns, y along its rows; inner corner (i, j) lies at
// (i·squareM, j·squareM, 0).
struct CharucoSpec {
  int squaresX = 10;
  int squaresY = 7;
  double squareM = 0.02;
  double markerM = 0.015;
  std::string dictionary = "DICT_4X4_50";
  cv::aruco::PREDEFINED_DICTIONARY_NAME dictionaryId = cv::aruco::DICT_4X4_50;
};
constexpr int kTexelsPerSquare = 100;

TexturedBoardSpec charucoTexture(const CharucoSpec& spec) {
  const cv::Ptr<cv::aruco::CharucoBoard> board = cv::aruco::CharucoBoard::create(
      spec.squaresX, spec.squaresY, static_cast<float>(spec.squareM),
      static_cast<float>(spec.markerM), cv::aruco::getPredefinedDictionary(spec.dictionaryId));
  cv::Mat drawn;
  board->draw(cv::Size(spec.squaresX * kTexelsPerSquare, spec.squaresY * kTexelsPerSquare), drawn,
              0, 1);
  TexturedBoardSpec texture;
  // Black 0.08, white 0.9: the chessboard's print.
  drawn.convertTo(texture.albedo, CV_32F, (0.9 - 0.08) / 255.0, 0.08);
  texture.texelM = spec.squareM / kTexelsPerSquare;
  texture.marginM = spec.squareM;
  return texture;
}

// A board pose 3-6 m in front of the rig, tilted, with the board's outline
// (four corners, board frame) inside both cameras' images (the 0.15 m
// baseline and the narrow 50 mm view rule out anything much closer for a
// board of useful size); `boardCentre` is the board point the random
// position is drawn for.
bool randomBoardPose(std::mt19937_64& rng, const RigCalibration& rig,
                     const std::vector<cv::Point3d>& outline, const cv::Vec3d& boardCentre,
                     BoardPose* pose) {
  std::uniform_real_distribution<double> dist(3.0, 6.0);
  std::uniform_real_distribution<double> tilt(-0.45, 0.45);
  std::uniform_real_distribution<double> spin(-0.3, 0.3);
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  for (int attempt = 0; attempt < 1000; ++attempt) {
    const double z = dist(rng);
    const double halfW = 0.5 * rig.imageSize.width * z / kReferenceFocalPx;
    const double halfH = 0.5 * rig.imageSize.height * z / kReferenceFocalPx;
    cv::Matx33d r;
    cv::Rodrigues(cv::Vec3d(tilt(rng), tilt(rng), spin(rng)), r);
    const cv::Vec3d centre(0.075 + unit(rng) * halfW * 0.6, unit(rng) * halfH * 0.6, z);
    BoardPose candidate{r, centre - r * boardCentre};
    bool inside = true;
    for (int c = 0; c < rig.cameraCount() && inside; ++c) {
      const auto ci = static_cast<std::size_t>(c);
      std::vector<cv::Point3d> inCam0;
      for (const cv::Point3d& p : outline) {
        const cv::Vec3d x = candidate.R * cv::Vec3d(p.x, p.y, p.z) + candidate.t;
        inCam0.emplace_back(x[0], x[1], x[2]);
      }
      cv::Vec3d rvec;
      cv::Rodrigues(rig.R[ci], rvec);
      std::vector<cv::Point2d> px;
      cv::projectPoints(inCam0, rvec, rig.T[ci], cv::Mat(rig.cameras[ci].K), rig.cameras[ci].D, px);
      for (const cv::Point2d& p : px) {
        inside = inside && p.x > 30 && p.y > 30 && p.x < rig.imageSize.width - 30 &&
                 p.y < rig.imageSize.height - 30;
      }
    }
    if (inside) {
      *pose = candidate;
      return true;
    }
  }
  return false;
}

}  // namespace

int main(int argc, char** argv) {
#if defined(__SANITIZE_THREAD__)
  // ThreadSanitizer build: OpenCV's worker pool (Debian's TBB) is not built
  // with TSan, so its hand-overs would be reported as races; run OpenCV's
  // loops on the calling thread and let TSan check alignd's own threads.
  cv::setNumThreads(1);
#endif
  CLI::App app{"Renders a synthetic flight of the reference rig with ground truth"};
  std::string outDir;
  FlightOptions flight;
  std::string climb;
  int trees = 0;
  double noise = 0.0;
  std::uint64_t seed = 1;
  int bits = 8;
  int chessboardPairs = 0;
  int charucoPairs = 0;
  int width = 1280;
  int height = 1024;
  int supersample = 2;
  std::string format = "png";
  app.add_option("--out", outDir, "output directory")->required();
  app.add_option("--frames", flight.frames, "frames per camera")->check(CLI::Range(1, 1000000));
  app.add_option("--fps", flight.fps, "frame rate (Hz)")->check(CLI::PositiveNumber);
  auto* altitude = app.add_option("--altitude", flight.altitudeM, "constant altitude (m)")
                       ->check(CLI::Range(1.0, 100000.0));
  app.add_option("--climb", climb, "altitude varying smoothly between A and B (m), as A:B")
      ->excludes(altitude);
  app.add_option("--speed", flight.speedMps, "ground speed (m/s)");
  app.add_option("--trees", trees, "number of raised patches along the track")
      ->check(CLI::NonNegativeNumber);
  app.add_option("--noise", noise, "Gaussian sensor noise sigma (DN)")
      ->check(CLI::NonNegativeNumber);
  app.add_option("--seed", seed, "scene, jitter and noise seed");
  app.add_option("--bits", bits, "output depth")->check(CLI::IsMember({8, 16}));
  app.add_option("--format", format, "frame file format (png or pgm)")
      ->check(CLI::IsMember({"png", "pgm"}));
  app.add_option("--jitter-deg", flight.jitterDeg, "per-frame attitude jitter sigma (deg)")
      ->check(CLI::NonNegativeNumber);
  app.add_option("--chessboard-pairs", chessboardPairs, "chessboard views to render")
      ->check(CLI::NonNegativeNumber);
  app.add_option("--charuco-pairs", charucoPairs,
                 "ChArUco views to render (10x7 squares of 2 cm, 1.5 cm DICT_4X4_50 markers)")
      ->check(CLI::NonNegativeNumber);
  app.add_option("--width", width, "image width (px)")->check(CLI::Range(16, 16384));
  app.add_option("--height", height, "image height (px)")->check(CLI::Range(16, 16384));
  app.add_option("--supersample", supersample, "rays per pixel along each axis")
      ->check(CLI::Range(1, 8));
  CLI11_PARSE(app, argc, argv);

  if (!climb.empty()) {
    double a = 0.0;
    double b = 0.0;
    char tail = 0;
    if (std::sscanf(climb.c_str(), "%lf:%lf%c", &a, &b, &tail) != 2 || !(a > 0.0) || !(b > 0.0)) {
      return fail("--climb: expected A:B with two positive altitudes in metres, got '" + climb +
                  "'");
    }
    flight.climb = true;
    flight.climbMinM = std::min(a, b);
    flight.climbMaxM = std::max(a, b);
  }
  flight.seed = seed;

  const RigCalibration rig = referenceRig(cv::Size(width, height));
  Result<RigAligner> aligner = RigAligner::create(rig);
  if (!aligner) return fail("reference rig: " + aligner.message());

  const fs::path out(outDir);
  std::error_code ec;
  for (const char* sub : {"cam0", "cam1"}) {
    fs::create_directories(out / sub, ec);
    if (ec) return fail((out / sub).string() + ": " + ec.message());
  }
  if (Status st = saveCalibration(rig, (out / "calibration.yml").string()); !st) {
    return fail(st.message());
  }

  const std::vector<FlightFrame> frames = planFlight(flight);
  const double trackLength = flight.speedMps * (flight.frames - 1) / flight.fps;
  const cv::Rect2d treeArea(-15.0, std::min(0.0, trackLength) - 10.0, 30.0,
                            std::abs(trackLength) + 20.0);
  const GroundScene scene(seed, GroundScene::randomTrees(seed, trees, treeArea));
  if (Status st = scene.save((out / "scene.yml").string()); !st) return fail(st.message());

  RenderSettings settings;
  settings.bits = bits;
  settings.noiseSigmaDn = noise;
  settings.noiseSeed = seed;
  // Camera 1 is 3 % more sensitive with a small black-level difference.
  settings.response = {CameraResponse{1.0, 0.0}, CameraResponse{1.03, 2.0}};

  const auto t0 = std::chrono::steady_clock::now();
  const RayCaster caster(rig, supersample);
  const int digits = 6;
  std::vector<GroundTruthRow> truth;
  ProgressLine progress;
  for (const FlightFrame& f : frames) {
    for (int c = 0; c < 2; ++c) {
      const cv::Mat image =
          caster.renderGround(c, f.pose, scene, settings, static_cast<std::uint64_t>(f.frame));
      const fs::path file = out / ("cam" + std::to_string(c)) / frameName(f.frame, digits, format);
      if (!writeImage(file, image)) return fail(file.string() + ": cannot write image");
    }
    GroundTruthRow row;
    row.frame = f.frame;
    row.timestampNs = f.timestampNs;
    row.altitudeM = f.altitudeM;
    row.plane = groundPlaneInCam0(f.pose);
    row.trueDisparityPx = trueDisparity(aligner.value(), row.plane);
    row.xM = f.pose.cam0Position[0];
    row.yM = f.pose.cam0Position[1];
    row.rollDeg = f.rollDeg;
    row.pitchDeg = f.pitchDeg;
    row.yawDeg = f.yawDeg;
    truth.push_back(row);
    progress.step(f.frame + 1, flight.frames, "frame %d/%d  altitude %.1f m  disparity %.3f px",
                  f.frame + 1, flight.frames, f.altitudeM, row.trueDisparityPx);
  }
  progress.finish();
  for (const char* sub : {"cam0", "cam1"}) {
    if (Status st = writeTimestamps(out / sub / "timestamps.csv", frames); !st) {
      return fail(st.message());
    }
  }
  if (Status st = writeGroundTruth((out / "ground_truth.csv").string(), truth); !st) {
    return fail(st.message());
  }

  if (chessboardPairs > 0) {
    const ChessboardSpec spec;
    for (const char* sub : {"chessboard/cam0", "chessboard/cam1"}) {
      fs::create_directories(out / sub, ec);
      if (ec) return fail((out / sub).string() + ": " + ec.message());
    }
    cv::FileStorage board((out / "chessboard" / "board.yml").string(), cv::FileStorage::WRITE);
    board << "inner_corners_cols" << spec.cols << "inner_corners_rows" << spec.rows
          << "square_size_m" << spec.squareM;
    board << "poses"
          << "[";
    std::mt19937_64 rng(seed * 31337u + 5u);
    const double sq = spec.squareM;
    const std::vector<cv::Point3d> outline = {{-sq, -sq, 0},
                                              {spec.cols * sq, -sq, 0},
                                              {-sq, spec.rows * sq, 0},
                                              {spec.cols * sq, spec.rows * sq, 0}};
    const cv::Vec3d boardCentre((spec.cols - 1) * sq * 0.5, (spec.rows - 1) * sq * 0.5, 0.0);
    for (int k = 0; k < chessboardPairs; ++k) {
      BoardPose pose;
      if (!randomBoardPose(rng, rig, outline, boardCentre, &pose)) {
        return fail("chessboard: no board pose fits both cameras at this image size");
      }
      for (int c = 0; c < 2; ++c) {
        const cv::Mat image = caster.renderChessboard(c, pose, spec, settings,
                                                      1'000'000u + static_cast<std::uint64_t>(k));
        char name[32];
        std::snprintf(name, sizeof name, "%03d.png", k);
        const fs::path file = out / "chessboard" / ("cam" + std::to_string(c)) / name;
        if (!writeImage(file, image)) return fail(file.string() + ": cannot write image");
      }
      board << "{"
            << "R" << cv::Mat(pose.R) << "t" << cv::Mat(pose.t) << "}";
      progress.step(k + 1, chessboardPairs, "chessboard %d/%d", k + 1, chessboardPairs);
    }
    board << "]";
    board.release();
    progress.finish();
  }
  if (charucoPairs > 0) {
    const CharucoSpec spec;
    const TexturedBoardSpec texture = charucoTexture(spec);
    for (const char* sub : {"charuco/cam0", "charuco/cam1"}) {
      fs::create_directories(out / sub, ec);
      if (ec) return fail((out / sub).string() + ": " + ec.message());
    }
    cv::FileStorage board((out / "charuco" / "board.yml").string(), cv::FileStorage::WRITE);
    board << "squares_x" << spec.squaresX << "squares_y" << spec.squaresY << "square_size_m"
          << spec.squareM << "marker_size_m" << spec.markerM << "dictionary" << spec.dictionary;
    board << "poses"
          << "[";
    // Its own generator: the chessboard views stay the same with or without these.
    std::mt19937_64 rng(seed * 7331u + 11u);
    const double w = spec.squaresX * spec.squareM;
    const double h = spec.squaresY * spec.squareM;
    const std::vector<cv::Point3d> outline = {{0, 0, 0}, {w, 0, 0}, {0, h, 0}, {w, h, 0}};
    const cv::Vec3d boardCentre(0.5 * w, 0.5 * h, 0.0);
    for (int k = 0; k < charucoPairs; ++k) {
      BoardPose pose;
      if (!randomBoardPose(rng, rig, outline, boardCentre, &pose)) {
        return fail("charuco: no board pose fits both cameras at this image size");
      }
      for (int c = 0; c < 2; ++c) {
        const cv::Mat image = caster.renderTexturedBoard(
            c, pose, texture, settings, 2'000'000u + static_cast<std::uint64_t>(k));
        char name[32];
        std::snprintf(name, sizeof name, "%03d.png", k);
        const fs::path file = out / "charuco" / ("cam" + std::to_string(c)) / name;
        if (!writeImage(file, image)) return fail(file.string() + ": cannot write image");
      }
      board << "{"
            << "R" << cv::Mat(pose.R) << "t" << cv::Mat(pose.t) << "}";
      progress.step(k + 1, charucoPairs, "charuco %d/%d", k + 1, charucoPairs);
    }
    board << "]";
    board.release();
    progress.finish();
  }
  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  std::printf(
      "wrote %s: %d frame pairs %dx%d %d-bit, calibration.yml, ground_truth.csv, scene.yml (%d "
      "trees)%s%s in %.1f s\n",
      out.string().c_str(), flight.frames, width, height, bits, trees,
      chessboardPairs > 0 ? (", " + std::to_string(chessboardPairs) + " chessboard pairs").c_str()
                          : "",
      charucoPairs > 0 ? (", " + std::to_string(charucoPairs) + " ChArUco pairs").c_str() : "",
      seconds);
  return 0;
}
