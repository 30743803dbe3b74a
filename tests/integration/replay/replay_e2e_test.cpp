// End to end: the real alignd binary replays a flight made by the real
// simulator and writes a session on the real filesystem; bad input is
// refused with the documented exit code and a message naming the cause.

#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

#include <filesystem>
#include <fstream>
#include <opencv2/imgcodecs.hpp>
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

constexpr int kFrames = 8;

// 640x512 keeps the test quick; the rig is the reference rig scaled to it. One
// ray per pixel: alignd-eval measures the alignment against the ground truth's
// geometry, which supersampling the pixels does not change.
fs::path flight() {
  static const fs::path dir =
      test::cachedFlight({"--frames", std::to_string(kFrames), "--altitude", "80", "--width", "640",
                          "--height", "512", "--noise", "1", "--seed", "3", "--supersample", "1"});
  return dir;
}

std::vector<std::string> replayArgs(const fs::path& out) {
  const fs::path f = flight();
  return {test::alignd(),  "replay",
          "--calibration", (f / "calibration.yml").string(),
          "--camera",      (f / "cam0").string(),
          "--camera",      (f / "cam1").string(),
          "--out",         out.string(),
          "--altitude",    "80",
          "--fast"};
}

TEST(ReplayEndToEnd, WritesEveryPairAndAnIndexThatMatchesTheFiles) {
  TempDir out("alignd-replay");
  const RunResult r = run(replayArgs(out.path()));
  ASSERT_EQ(r.code, 0) << r.out << r.err;
  const fs::path session = test::sessionFromOutput(r.out);
  ASSERT_FALSE(session.empty()) << r.out;
  ASSERT_TRUE(fs::is_directory(session));
  EXPECT_NE(r.out.find("sets: " + std::to_string(kFrames) + " paired, " + std::to_string(kFrames) +
                       " aligned, " + std::to_string(kFrames) + " written"),
            std::string::npos)
      << r.out;

  auto rows = readIndex((session / "index.csv").string());
  ASSERT_TRUE(rows) << rows.message();
  ASSERT_EQ(rows->size(), static_cast<std::size_t>(kFrames));
  std::uint64_t expectSeq = 0;
  for (const IndexRow& row : rows.value()) {
    EXPECT_EQ(row.seq, expectSeq++);
    ASSERT_EQ(row.files.size(), 2u);
    ASSERT_EQ(row.timestampsNs.size(), 2u);
    EXPECT_EQ(row.timestampsNs[0], row.timestampsNs[1]);  // one trigger instant per set
    EXPECT_NEAR(row.disparityPx, rows->front().disparityPx, 1e-9);
    EXPECT_GT(row.disparityPx, 0.0);
    for (const std::string& file : row.files) {
      const cv::Mat img = cv::imread((session / file).string(), cv::IMREAD_UNCHANGED);
      ASSERT_FALSE(img.empty()) << file;
      EXPECT_EQ(img.cols, 640);
      EXPECT_EQ(img.rows, 512);
      EXPECT_EQ(img.type(), CV_8UC1);
    }
  }
  // Exactly the files the index names, nothing else (no temporaries left).
  std::size_t frameFiles = 0;
  for (const auto& e : fs::recursive_directory_iterator(session)) {
    if (!e.is_regular_file()) continue;
    const std::string name = e.path().filename().string();
    EXPECT_EQ(name.find(".tmp"), std::string::npos) << e.path();
    if (e.path().parent_path().filename().string().rfind("cam", 0) == 0) ++frameFiles;
  }
  EXPECT_EQ(frameFiles, static_cast<std::size_t>(2 * kFrames));
}

// The aligned pairs against the simulator's ground truth, measured by the
// real alignd-eval (flat ground at 80 m, alignd told the same altitude).
TEST(ReplayEndToEnd, AlignedPairsAreWithinHalfAPixelOfTheGroundTruth) {
  TempDir out("alignd-replay");
  const RunResult r = run(replayArgs(out.path()));
  ASSERT_EQ(r.code, 0) << r.out << r.err;
  const RunResult e =
      run({test::binary("tools/eval/alignd-eval"), "--session", test::sessionFromOutput(r.out),
           "--truth", flight().string(), "--step", "4", "--json"});
  ASSERT_EQ(e.code, 0) << e.out << e.err;
  const auto doc = nlohmann::json::parse(e.out);
  const double mean = doc.at("epe").at("mean_px").get<double>();
  EXPECT_LT(mean, 0.5);
  EXPECT_GT(doc.at("epe").at("samples").get<double>(), 1000.0);
  EXPECT_EQ(doc.at("frames").size(), static_cast<std::size_t>(kFrames));
}

// The same flight aligned with a disparity 2 px off is measured as such: the
// check above can fail.
TEST(ReplayEndToEnd, AWrongDisparityIsMeasuredAsMisaligned) {
  TempDir out("alignd-replay");
  auto args = replayArgs(out.path());
  const RunResult good = run(args);
  ASSERT_EQ(good.code, 0) << good.err;
  const RunResult ge =
      run({test::binary("tools/eval/alignd-eval"), "--session", test::sessionFromOutput(good.out),
           "--truth", flight().string(), "--step", "4", "--json"});
  ASSERT_EQ(ge.code, 0) << ge.err;
  const double truePx = nlohmann::json::parse(ge.out).at("frames").at(0).at("disparity_px");
  TempDir out2("alignd-replay");
  args = replayArgs(out2.path());
  args.resize(args.size() - 3);  // drop --altitude 80 --fast
  args.insert(args.end(), {"--disparity", std::to_string(truePx + 2.0), "--fast"});
  const RunResult bad = run(args);
  ASSERT_EQ(bad.code, 0) << bad.err;
  const RunResult be =
      run({test::binary("tools/eval/alignd-eval"), "--session", test::sessionFromOutput(bad.out),
           "--truth", flight().string(), "--step", "4", "--json"});
  ASSERT_EQ(be.code, 0) << be.err;
  EXPECT_NEAR(nlohmann::json::parse(be.out).at("epe").at("mean_px").get<double>(), 2.0, 0.3);
}

TEST(ReplayEndToEnd, TwoRunsMakeTwoSessionsAndLeaveTheFirstUntouched) {
  TempDir out("alignd-replay");
  const RunResult a = run(replayArgs(out.path()));
  ASSERT_EQ(a.code, 0) << a.err;
  const fs::path first = test::sessionFromOutput(a.out);
  const std::string indexBefore = test::readFile(first / "index.csv");
  const RunResult b = run(replayArgs(out.path()));
  ASSERT_EQ(b.code, 0) << b.err;
  const fs::path second = test::sessionFromOutput(b.out);
  EXPECT_NE(first, second);
  EXPECT_EQ(test::readFile(first / "index.csv"), indexBefore);
}

// --- bad input: exit code 2, a message that names the cause, nothing written

void expectRefused(const RunResult& r, const std::string& mentions, const fs::path& out) {
  EXPECT_EQ(r.code, 2) << r.out << r.err;
  EXPECT_NE(r.err.find(mentions), std::string::npos) << "stderr: " << r.err;
  std::size_t entries = 0;
  if (fs::exists(out)) {
    for ([[maybe_unused]] const auto& e : fs::recursive_directory_iterator(out)) ++entries;
  }
  EXPECT_EQ(entries, 0u) << "bad input must not leave a session behind";
}

TEST(ReplayBadInput, MissingCalibrationIsNamed) {
  TempDir out("alignd-replay");
  TempDir work("alignd-cal");
  auto args = replayArgs(out.path());
  args[3] = (work / "nope.yml").string();
  expectRefused(run(args), "nope.yml", out.path());
}

TEST(ReplayBadInput, CorruptCalibrationIsNamedWithTheField) {
  TempDir out("alignd-replay");
  TempDir work("alignd-cal");
  // The real calibration with its focal length made non-finite.
  std::string text = test::readFile(flight() / "calibration.yml");
  const auto m1 = text.find("M1");
  ASSERT_NE(m1, std::string::npos);
  const auto data = text.find("data:", m1);
  const auto first = text.find_first_of("0123456789-", data);
  const auto comma = text.find_first_of(",]", first);
  text.replace(first, comma - first, ".nan");
  const fs::path bad = work / "bad.yml";
  std::ofstream(bad) << text;
  auto args = replayArgs(out.path() / "s");
  args[3] = bad.string();
  expectRefused(run(args), "M1", out.path() / "s");
}

TEST(ReplayBadInput, TruncatedCalibrationIsRefused) {
  TempDir out("alignd-replay");
  TempDir work("alignd-cal");
  const std::string text = test::readFile(flight() / "calibration.yml");
  const fs::path bad = work / "cut.yml";
  std::ofstream(bad) << text.substr(0, text.size() / 2);
  auto args = replayArgs(out.path() / "s");
  args[3] = bad.string();
  expectRefused(run(args), "cut.yml", out.path() / "s");
}

TEST(ReplayBadInput, MissingCameraDirectoryIsNamed) {
  TempDir out("alignd-replay");
  auto args = replayArgs(out.path() / "s");
  args[7] = (out.path() / "no-such-camera").string();
  expectRefused(run(args), "no-such-camera", out.path() / "s");
}

TEST(ReplayBadInput, ImagesOfAnotherSizeThanTheCalibrationAreRefused) {
  TempDir out("alignd-replay");
  TempDir work("alignd-cam");
  // A camera directory whose frames are half the calibrated size.
  fs::create_directories(work / "small");
  for (int i = 0; i < 2; ++i) {
    cv::Mat img(256, 320, CV_8UC1, cv::Scalar(100 + i));
    cv::imwrite((work.path() / "small" / ("00000" + std::to_string(i) + ".png")).string(), img);
  }
  auto args = replayArgs(out.path() / "s");
  args[7] = (work.path() / "small").string();
  expectRefused(run(args), "320x256", out.path() / "s");
}

TEST(ReplayBadInput, UnknownConfigKeyIsNamed) {
  TempDir out("alignd-replay");
  TempDir work("alignd-cfg");
  const fs::path f = flight();
  const fs::path cfg = work / "alignd.yaml";
  std::ofstream(cfg) << "calibration: " << (f / "calibration.yml").string() << "\n"
                     << "cameras:\n"
                     << "  - source: replay\n    replay: {path: " << (f / "cam0").string() << "}\n"
                     << "  - source: replay\n    replay: {path: " << (f / "cam1").string() << "}\n"
                     << "storage: {root: " << (out.path() / "s").string() << ", formta: pgm}\n";
  expectRefused(run({test::alignd(), "--config", cfg.string()}), "storage.formta",
                out.path() / "s");
}

TEST(ReplayWithConfig, TheSameRunFromAConfigFileWritesTheSession) {
  TempDir out("alignd-replay");
  TempDir work("alignd-cfg");
  const fs::path f = flight();
  const fs::path cfg = work / "alignd.yaml";
  std::ofstream(cfg) << "calibration: " << (f / "calibration.yml").string() << "\n"
                     << "cameras:\n"
                     << "  - source: replay\n    replay: {path: " << (f / "cam0").string()
                     << ", fast: true}\n"
                     << "  - source: replay\n    replay: {path: " << (f / "cam1").string()
                     << ", fast: true}\n"
                     << "disparity: {mode: altitude, altitude_m: 80}\n"
                     << "storage: {root: " << out.path().string() << ", format: tiff}\n"
                     << "health: {socket: " << (work.path() / "alignd.sock").string() << "}\n";
  const RunResult r = run({test::alignd(), "--config", cfg.string()});
  ASSERT_EQ(r.code, 0) << r.out << r.err;
  const fs::path session = test::sessionFromOutput(r.out);
  auto rows = readIndex((session / "index.csv").string());
  ASSERT_TRUE(rows) << rows.message();
  ASSERT_EQ(rows->size(), static_cast<std::size_t>(kFrames));
  EXPECT_EQ(fs::path(rows->front().files[0]).extension(), ".tif");
}

}  // namespace
}  // namespace alignd
