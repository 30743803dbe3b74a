// End to end: disparity tracking and per-set quality. The real alignd binary
// replays a climbing flight made by the real simulator, once with the
// disparity tracked from the images (started from a wrong value) and once
// with the same wrong value fixed; the index, the ground truth and the real
// alignd-eval say whether the tracker found the ground.

#include <gtest/gtest.h>

#include <algorithm>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>
#include <vector>

#include "daemon/storage/session_writer.h"
#include "tests/support/process.h"

namespace alignd {
namespace {

namespace fs = std::filesystem;
using test::run;
using test::RunResult;
using test::TempDir;

constexpr int kFrames = 20;
constexpr double kWrongPx = 15.0;  // the flight's true disparity is 17.7..22.7 px

// One ray per pixel: the tracker's last maps land on the same frames as on a
// supersampled rendering of this flight, and its last disparity within 0.02 px.
fs::path climbingFlight() {
  static const fs::path dir =
      test::cachedFlight({"--frames", std::to_string(kFrames), "--climb", "70:90", "--width", "640",
                          "--height", "512", "--noise", "1", "--seed", "5", "--supersample", "1"});
  return dir;
}

// true_disparity_px per frame, from the simulator's ground_truth.csv.
std::vector<double> trueDisparities() {
  std::ifstream in(climbingFlight() / "ground_truth.csv");
  std::string line;
  std::getline(in, line);
  std::vector<std::string> header;
  {
    std::stringstream ss(line);
    for (std::string f; std::getline(ss, f, ',');) header.push_back(f);
  }
  int col = -1;
  for (std::size_t i = 0; i < header.size(); ++i) {
    if (header[i] == "true_disparity_px") col = static_cast<int>(i);
  }
  std::vector<double> out;
  if (col < 0) return out;
  while (std::getline(in, line)) {
    std::stringstream ss(line);
    std::string f;
    for (int i = 0; i <= col && std::getline(ss, f, ','); ++i) {
    }
    out.push_back(std::stod(f));
  }
  return out;
}

// Paced, as on the aircraft: new maps are built between two frames. The
// tracker works on the recorded timestamps (5 FPS), so its dynamics are the
// flight's whatever the pace; the tracked runs go at a quarter of the
// recorded rate so that a sanitizer build on a loaded machine still measures
// and builds each map before the next frame, and the frame a new map lands on
// is the flight's, not the machine's (at half the rate an ASan run beside two
// builds ended 1.4 px behind the climb). Runs whose disparity never moves go
// as fast as they can.
std::vector<std::string> replayArgs(const fs::path& out, std::vector<std::string> disparity,
                                    std::vector<std::string> pace) {
  const fs::path f = climbingFlight();
  std::vector<std::string> args = {test::alignd(),  "replay",
                                   "--calibration", (f / "calibration.yml").string(),
                                   "--camera",      (f / "cam0").string(),
                                   "--camera",      (f / "cam1").string(),
                                   "--out",         out.string(),
                                   "--min-free-mb", "0"};
  args.insert(args.end(), disparity.begin(), disparity.end());
  args.insert(args.end(), pace.begin(), pace.end());
  return args;
}

struct Replayed {
  fs::path session;
  std::vector<IndexRow> rows;
};

Replayed replay(const fs::path& out, std::vector<std::string> disparity) {
  const bool tracked = std::find(disparity.begin(), disparity.end(), "auto") != disparity.end();
  Replayed r;
  const RunResult p = run(replayArgs(
      out, std::move(disparity),
      tracked ? std::vector<std::string>{"--rate", "1.25"} : std::vector<std::string>{"--fast"}));
  EXPECT_EQ(p.code, 0) << p.out << p.err;
  r.session = test::sessionFromOutput(p.out);
  auto rows = readIndex(r.session / "index.csv");
  EXPECT_TRUE(rows) << rows.message();
  if (rows) r.rows = rows.value();
  return r;
}

double meanSsimOfLast(const std::vector<IndexRow>& rows, std::size_t n) {
  double sum = 0.0;
  for (std::size_t i = rows.size() - n; i < rows.size(); ++i) sum += rows[i].ssim.value_or(-1.0);
  return sum / static_cast<double>(n);
}

// Mean ground EPE of the last set, from the real alignd-eval.
double lastSetEpe(const fs::path& session) {
  const RunResult e = run({test::binary("tools/eval/alignd-eval"), "--session", session.string(),
                           "--truth", climbingFlight().string(), "--json"});
  EXPECT_EQ(e.code, 0) << e.out << e.err;
  const auto doc = nlohmann::json::parse(e.out);
  return doc.at("frames").back().at("cameras").at(0).at("epe").at("mean_px").get<double>();
}

TEST(TrackingEndToEnd, AutoFindsTheGroundDisparityFromAWrongStartAndScoresEverySet) {
  const std::vector<double> truth = trueDisparities();
  ASSERT_EQ(truth.size(), static_cast<std::size_t>(kFrames));
  TempDir outAuto("alignd-track");
  TempDir outFixed("alignd-track");
  const Replayed tracked = replay(
      outAuto.path(), {"--disparity", "auto", "--start-disparity", std::to_string(kWrongPx)});
  const Replayed fixed = replay(outFixed.path(), {"--disparity", std::to_string(kWrongPx)});
  ASSERT_EQ(tracked.rows.size(), static_cast<std::size_t>(kFrames));
  ASSERT_EQ(fixed.rows.size(), static_cast<std::size_t>(kFrames));

  // The run starts at the given value and moves to tracked maps.
  EXPECT_EQ(tracked.rows.front().disparitySource, "fixed");
  EXPECT_NEAR(tracked.rows.front().disparityPx, kWrongPx, 1e-6);
  std::size_t trackedRows = 0;
  for (const IndexRow& row : tracked.rows) trackedRows += row.disparitySource == "tracked";
  EXPECT_GE(trackedRows, 5u);
  EXPECT_EQ(tracked.rows.back().disparitySource, "tracked");
  // It ends on the ground: within 0.3 px of the truth of the last frame.
  EXPECT_NEAR(tracked.rows.back().disparityPx, truth.back(), 0.3);
  // The fixed run never moves.
  for (const IndexRow& row : fixed.rows) {
    EXPECT_EQ(row.disparitySource, "fixed");
    EXPECT_NEAR(row.disparityPx, kWrongPx, 1e-6);
  }

  // Every set is scored (at the configured 1/2 scale) and flagged where it
  // scores below the default threshold 0.80; flagged sets are stored.
  for (const Replayed* r : {&tracked, &fixed}) {
    for (const IndexRow& row : r->rows) {
      ASSERT_TRUE(row.ssim.has_value()) << "seq " << row.seq;
      EXPECT_EQ(row.ssimScale.value_or(0), 2) << "seq " << row.seq;
      if (std::fabs(*row.ssim - 0.80) > 1e-4) {
        EXPECT_EQ(row.lowQuality, *row.ssim < 0.80) << "seq " << row.seq << " ssim " << *row.ssim;
      }
    }
  }
  EXPECT_GT(meanSsimOfLast(tracked.rows, 5), meanSsimOfLast(fixed.rows, 5) + 0.2);
  EXPECT_GT(tracked.rows.back().ssim.value(), 0.85);

  // The ground truth's own measure agrees: the last tracked set is aligned to
  // a fraction of a pixel, the fixed one is several pixels off.
  EXPECT_LT(lastSetEpe(tracked.session), 0.3);
  EXPECT_GT(lastSetEpe(fixed.session), 5.0);
}

TEST(TrackingEndToEnd, QualityCanBeTurnedOffAndThenTheIndexHasNoScores) {
  TempDir out("alignd-track");
  const Replayed r = replay(out.path(), {"--disparity", std::to_string(kWrongPx), "--no-quality"});
  ASSERT_EQ(r.rows.size(), static_cast<std::size_t>(kFrames));
  for (const IndexRow& row : r.rows) {
    EXPECT_FALSE(row.ssim.has_value());
    EXPECT_FALSE(row.ssimScale.has_value());
  }
}

// --- config errors name the key: exit 2, nothing written

void expectConfigRefused(const std::string& sections, const std::string& mentions) {
  TempDir out("alignd-track");
  TempDir work("alignd-track-cfg");
  const fs::path f = climbingFlight();
  const fs::path cfg = work / "alignd.yaml";
  std::ofstream(cfg) << "calibration: " << (f / "calibration.yml").string() << "\n"
                     << "cameras:\n"
                     << "  - source: replay\n    replay: {path: " << (f / "cam0").string() << "}\n"
                     << "  - source: replay\n    replay: {path: " << (f / "cam1").string() << "}\n"
                     << "storage: {root: " << (out.path() / "s").string() << "}\n"
                     << sections;
  const RunResult r = run({test::alignd(), "--config", cfg.string()});
  EXPECT_EQ(r.code, 2) << r.out << r.err;
  EXPECT_NE(r.err.find(mentions), std::string::npos) << "stderr: " << r.err;
  EXPECT_FALSE(fs::exists(out.path() / "s")) << "bad config must not leave a session behind";
}

TEST(TrackingConfig, ErrorsNameTheTrackerAndQualityKeys) {
  expectConfigRefused("disparity: {mode: auto}\ntracker: {tile_size: 48}\n", "tracker.tile_size");
  expectConfigRefused("disparity: {mode: auto}\ntracker: {every_n_frames: 0}\n",
                      "tracker.every_n_frames");
  expectConfigRefused("disparity: {mode: auto}\ntracker: {downscale: 3}\n", "tracker.downscale");
  expectConfigRefused("disparity: {mode: auto}\ntracker: {treshold_px: 0.1}\n",
                      "tracker.treshold_px");
  expectConfigRefused("disparity: {mode: auto, px: 3, altitude_m: 80}\n", "disparity.altitude_m");
  expectConfigRefused("quality: {flag_below: 2}\n", "quality.flag_below");
  expectConfigRefused("disparity: {mode: guess}\n", "fixed, altitude, auto");
}

// At half the recorded rate (the tracked runs above go at a quarter): this
// test asks only that a map rebuild lands before the flight ends, with
// 400 ms per set to do it in.
TEST(TrackingConfig, AutoModeFromAConfigFileTracks) {
  TempDir out("alignd-track");
  TempDir work("alignd-track-cfg");
  const fs::path f = climbingFlight();
  const fs::path cfg = work / "alignd.yaml";
  std::ofstream(cfg) << "calibration: " << (f / "calibration.yml").string() << "\n"
                     << "cameras:\n"
                     << "  - source: replay\n    replay: {path: " << (f / "cam0").string()
                     << ", rate: 2.5}\n"
                     << "  - source: replay\n    replay: {path: " << (f / "cam1").string()
                     << ", rate: 2.5}\n"
                     << "disparity: {mode: auto, px: " << kWrongPx << "}\n"
                     << "tracker: {every_n_frames: 1}\n"
                     << "quality: {downscale: 4, flag_below: 0.5}\n"
                     << "storage: {root: " << out.path().string() << ", min_free_mb: 0}\n"
                     << "health: {socket: " << (work.path() / "alignd.sock").string() << "}\n";
  const RunResult r = run({test::alignd(), "--config", cfg.string()});
  ASSERT_EQ(r.code, 0) << r.out << r.err;
  auto rows = readIndex(fs::path(test::sessionFromOutput(r.out)) / "index.csv");
  ASSERT_TRUE(rows) << rows.message();
  ASSERT_EQ(rows->size(), static_cast<std::size_t>(kFrames));
  EXPECT_EQ(rows->back().disparitySource, "tracked");
  EXPECT_EQ(rows->back().ssimScale.value_or(0), 4);
  for (const IndexRow& row : rows.value()) {
    ASSERT_TRUE(row.ssim.has_value());
    if (std::fabs(*row.ssim - 0.5) > 1e-4) {
      EXPECT_EQ(row.lowQuality, *row.ssim < 0.5);
    }
  }
}

}  // namespace
}  // namespace alignd
