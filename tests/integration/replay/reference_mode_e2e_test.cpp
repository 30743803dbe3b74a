// Reference-geometry mode end to end: the real alignd replays a flight of the
// real simulator (flat ground at 80 m) in both output geometries, and the real
// alignd-eval measures each session's end-point error against the ground
// truth in that session's own output frame.

#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "tests/support/process.h"

namespace alignd {
namespace {

namespace fs = std::filesystem;
using test::run;
using test::RunResult;
using test::TempDir;

constexpr int kFrames = 6;

// One ray per pixel (the flights here): alignd-eval measures against the
// ground truth's geometry, and the tracker settles on the same ground as on a
// supersampled rendering.
fs::path flight() {
  static const fs::path dir =
      test::cachedFlight({"--frames", std::to_string(kFrames), "--altitude", "80", "--width", "640",
                          "--height", "512", "--noise", "1", "--seed", "5", "--supersample", "1"});
  return dir;
}

struct Measured {
  double mean = 0.0, p95 = 0.0, max = 0.0, samples = 0.0;
  std::string log;  // alignd's stderr
};

// Replays the flight with `modeArgs` and measures the session with the same
// geometry arguments given to alignd-eval.
Measured replayAndMeasure(const std::vector<std::string>& modeArgs) {
  TempDir out("alignd-refmode");
  const fs::path f = flight();
  std::vector<std::string> args = {test::alignd(),  "replay",
                                   "--calibration", (f / "calibration.yml").string(),
                                   "--camera",      (f / "cam0").string(),
                                   "--camera",      (f / "cam1").string(),
                                   "--out",         out.path().string(),
                                   "--altitude",    "80",
                                   "--fast"};
  args.insert(args.end(), modeArgs.begin(), modeArgs.end());
  const RunResult r = run(args);
  EXPECT_EQ(r.code, 0) << r.out << r.err;
  std::vector<std::string> eval = {test::binary("tools/eval/alignd-eval"),
                                   "--session",
                                   test::sessionFromOutput(r.out),
                                   "--truth",
                                   f.string(),
                                   "--step",
                                   "2",
                                   "--json"};
  eval.insert(eval.end(), modeArgs.begin(), modeArgs.end());
  const RunResult e = run(eval);
  EXPECT_EQ(e.code, 0) << e.out << e.err;
  Measured m;
  m.log = r.err + r.out;
  if (e.code != 0) return m;
  const auto doc = nlohmann::json::parse(e.out);
  m.mean = doc.at("epe").at("mean_px").get<double>();
  m.p95 = doc.at("epe").at("p95_px").get<double>();
  m.max = doc.at("epe").at("max_px").get<double>();
  m.samples = doc.at("epe").at("samples").get<double>();
  EXPECT_EQ(doc.at("frames").size(), static_cast<std::size_t>(kFrames));
  return m;
}

void print(const char* what, const Measured& m) {
  std::printf("%s: EPE mean %.4f px, p95 %.4f px, max %.4f px, %.0f samples\n", what, m.mean, m.p95,
              m.max, m.samples);
}

// Flat ground, the disparity of the true altitude: the reference-geometry
// output is as accurate as the rectified one (both below 0.1 px mean), with
// the reference undistorted (this rig's lens moves pixels by more than 0.1 px)
// and with the reference's lens kept (passed through, one remap per pair).
TEST(ReferenceModeEndToEnd, FlatGroundIsAlignedAsWellAsInTheRectifiedMode) {
  const Measured rectified = replayAndMeasure({});
  const Measured undistorted = replayAndMeasure({"--align-mode", "reference"});
  const Measured passthrough =
      replayAndMeasure({"--align-mode", "reference", "--reference-passthrough-px", "1000"});
  print("rectified", rectified);
  print("reference (undistorted)", undistorted);
  print("reference (passed through)", passthrough);
  EXPECT_NE(undistorted.log.find("undistorted (one remap)"), std::string::npos) << undistorted.log;
  EXPECT_NE(passthrough.log.find("passed through"), std::string::npos) << passthrough.log;
  for (const Measured* m : {&rectified, &undistorted, &passthrough}) {
    EXPECT_GT(m->samples, 10000.0);
    EXPECT_LT(m->mean, 0.1);
    EXPECT_LT(m->p95, 0.2);
  }
  // Same model, another output frame: the means agree to a few hundredths.
  EXPECT_NEAR(undistorted.mean, rectified.mean, 0.03);
  EXPECT_NEAR(passthrough.mean, rectified.mean, 0.03);
}

// A wrong disparity is measured as a misalignment in reference mode too, so
// the EPE above can fail.
TEST(ReferenceModeEndToEnd, AWrongDisparityIsMeasuredAsMisaligned) {
  TempDir out("alignd-refmode");
  const fs::path f = flight();
  const RunResult r =
      run({test::alignd(), "replay", "--calibration", (f / "calibration.yml").string(), "--camera",
           (f / "cam0").string(), "--camera", (f / "cam1").string(), "--out", out.path().string(),
           "--disparity", "0", "--fast", "--align-mode", "reference"});
  ASSERT_EQ(r.code, 0) << r.out << r.err;
  const RunResult e =
      run({test::binary("tools/eval/alignd-eval"), "--session", test::sessionFromOutput(r.out),
           "--truth", f.string(), "--json", "--align-mode", "reference"});
  ASSERT_EQ(e.code, 0) << e.out << e.err;
  EXPECT_GT(nlohmann::json::parse(e.out).at("epe").at("mean_px").get<double>(), 5.0);
}

// `disparity.mode: auto` in reference mode, from a config file: the tracker
// measures the residual along RigAligner::alignedShiftPerPixel on the
// reference-geometry output and moves from a wrong start (15 px) to the
// ground of a flat flight at 80 m (19.9 px), at the recorded pace. Flat ground
// so that what is asserted is where the tracker settles, not how many frames
// a map rebuild takes on this machine (following a climb is the tracking
// test's job, in the rectified mode). The output keeps the reference's field
// of view, so at 640x512 the overlap holds only 3 of the default 64 px tiles
// (fewer than min_tiles, every measurement would be refused): 32 px tiles.
// Replayed at half the recorded rate: the tracker works on the recorded
// timestamps, so it measures the same sets, but a sanitizer build on a loaded
// machine has 400 ms per set for the map rebuild (it settles at set 5 in a
// release build, at set 9 at 5 FPS under ASan on a loaded machine: 16 sets
// leave it until set 11).
TEST(ReferenceModeEndToEnd, AutoFindsTheGroundFromAWrongStart) {
  constexpr int kTrackFrames = 16;
  const fs::path f = test::cachedFlight({"--frames", std::to_string(kTrackFrames), "--altitude",
                                         "80", "--width", "640", "--height", "512", "--noise", "1",
                                         "--seed", "5", "--supersample", "1"});
  TempDir out("alignd-refmode");
  TempDir work("alignd-refmode-cfg");
  const fs::path cfg = work.path() / "alignd.yaml";
  std::ofstream(cfg) << "calibration: " << (f / "calibration.yml").string() << "\n"
                     << "cameras:\n"
                     << "  - source: replay\n    replay: {path: " << (f / "cam0").string()
                     << ", rate: 2.5}\n"
                     << "  - source: replay\n    replay: {path: " << (f / "cam1").string()
                     << ", rate: 2.5}\n"
                     << "align: {mode: reference}\n"
                     << "disparity: {mode: auto, px: 15}\n"
                     << "tracker: {tile_size: 32}\n"
                     << "storage: {root: " << out.path().string() << ", min_free_mb: 0}\n"
                     << "health: {socket: " << (work.path() / "alignd.sock").string() << "}\n";
  const RunResult r = run({test::alignd(), "--config", cfg.string()});
  ASSERT_EQ(r.code, 0) << r.out << r.err;
  const RunResult e =
      run({test::binary("tools/eval/alignd-eval"), "--session", test::sessionFromOutput(r.out),
           "--truth", f.string(), "--json", "--align-mode", "reference"});
  ASSERT_EQ(e.code, 0) << e.out << e.err;
  const auto doc = nlohmann::json::parse(e.out);
  const auto& frames = doc.at("frames");
  ASSERT_EQ(frames.size(), static_cast<std::size_t>(kTrackFrames));
  EXPECT_NEAR(frames.front().at("disparity_px").get<double>(), 15.0, 1e-6);
  EXPECT_GT(frames.front().at("cameras").at(0).at("epe").at("mean_px").get<double>(), 3.0);
  for (std::size_t i = 0; i < frames.size(); ++i) {
    const auto& fr = frames[i];
    std::printf("set %zu: disparity %.3f px, true %.3f px, EPE mean %.3f px\n", i,
                fr.at("disparity_px").get<double>(), fr.at("true_disparity_px").get<double>(),
                fr.at("cameras").at(0).at("epe").at("mean_px").get<double>());
  }
  // The last four sets are on the ground: the disparity in use within 0.3 px
  // of the truth, and the ground truth's own measure agrees.
  for (std::size_t i = frames.size() - 4; i < frames.size(); ++i) {
    const auto& fr = frames[i];
    EXPECT_NEAR(fr.at("disparity_px").get<double>(), fr.at("true_disparity_px").get<double>(), 0.3)
        << "set " << i;
    EXPECT_LT(fr.at("cameras").at(0).at("epe").at("mean_px").get<double>(), 0.3) << "set " << i;
  }
}

TEST(ReferenceModeBadInput, UnknownAlignModeIsRefused) {
  TempDir out("alignd-refmode");
  const fs::path f = flight();
  const RunResult r =
      run({test::alignd(), "replay", "--calibration", (f / "calibration.yml").string(), "--camera",
           (f / "cam0").string(), "--camera", (f / "cam1").string(), "--out", out.path().string(),
           "--fast", "--align-mode", "sideways"});
  EXPECT_NE(r.code, 0);
  EXPECT_NE((r.out + r.err).find("align-mode"), std::string::npos) << r.out << r.err;
  // Nothing written: alignd names its session directories by their start
  // time, so whatever it left would be an entry of the output directory.
  EXPECT_TRUE(fs::is_empty(out.path())) << "bad input must not leave a session behind";
}

}  // namespace
}  // namespace alignd
