// Bad input end to end, where the unit tests of the parts do not reach: the
// real alignd replay fed a truncated video, a video of another pixel format
// and size, an image directory with a missing or a corrupt frame, and the
// calibration files the fuzzer found. Each is answered with a message naming
// the cause and the documented exit code (2: refused before start, nothing
// written; 1: ended by an input error while running, everything written so far
// intact and consistent).

#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "tests/integration/reliability/reliability_support.h"
#include "tests/support/paths.h"
#include "tests/support/process.h"

namespace alignd {
namespace {

namespace fs = std::filesystem;
using test::RunResult;
using test::TempDir;

constexpr int kWidth = 640;
constexpr int kHeight = 512;
constexpr int kFrames = 24;

fs::path flight() {
  static const fs::path dir = test::cachedFlight(
      {"--frames", std::to_string(kFrames), "--altitude", "80", "--width", std::to_string(kWidth),
       "--height", std::to_string(kHeight), "--supersample", "1", "--seed", "11"});
  return dir;
}

RunResult replay(const fs::path& calibration, const fs::path& cam0, const fs::path& cam1,
                 const fs::path& out) {
  return test::run({test::alignd(), "replay", "--calibration", calibration.string(), "--camera",
                    cam0.string(), "--camera", cam1.string(), "--out", out.string(), "--altitude",
                    "80", "--fast"});
}

std::size_t entries(const fs::path& dir) {
  std::size_t n = 0;
  std::error_code ec;
  for ([[maybe_unused]] const auto& e : fs::recursive_directory_iterator(dir, ec)) ++n;
  return n;
}

void expectRefused(const RunResult& r, const std::string& mentions, const fs::path& out) {
  EXPECT_EQ(r.code, 2) << r.out << r.err;
  EXPECT_NE(r.err.find(mentions), std::string::npos) << "stderr: " << r.err;
  EXPECT_EQ(entries(out), 0u) << "refused input must not leave a session behind";
}

// Ended while running: exit 1, the cause named, the session consistent.
void expectEndedByInput(const RunResult& r, const std::string& mentions, const fs::path& out) {
  EXPECT_EQ(r.code, 1) << r.out << r.err;
  EXPECT_NE(r.err.find(mentions), std::string::npos) << "stderr: " << r.err;
  const auto s = test::sessions(out);
  ASSERT_EQ(s.size(), 1u);
  const test::SessionCheck c = test::checkSession(*s.begin(), kWidth, kHeight);
  EXPECT_EQ(c.temporary, 0u);
  EXPECT_EQ(c.unnamed, 0u);
}

// ffmpeg encodes a camera directory as FFV1 in Matroska (lossless).
bool encode(const fs::path& frames, const fs::path& video, const std::string& extra = "") {
  const std::string cmd = "ffmpeg -v error -y -framerate 10 -i '" + (frames / "%06d.png").string() +
                          "' " + extra + " -c:v ffv1 '" + video.string() + "'";
  return std::system(cmd.c_str()) == 0 && fs::exists(video);
}

bool haveFfmpeg() {
  return std::system("ffmpeg -version >/dev/null 2>&1") == 0;
}

TEST(BadInputEndToEnd, TruncatedVideoEndsWithTheFrameNamedAndTheSessionIntact) {
  if (!haveFfmpeg()) GTEST_SKIP() << "ffmpeg not installed (tools/install-deps test)";
  TempDir work("alignd-bad");
  const fs::path v0 = work / "cam0.mkv", v1 = work / "cam1.mkv";
  ASSERT_TRUE(encode(flight() / "cam0", v0));
  ASSERT_TRUE(encode(flight() / "cam1", v1));
  fs::resize_file(v1, fs::file_size(v1) / 2);  // cut in the middle of a frame
  const RunResult r = replay(flight() / "calibration.yml", v0, v1, work / "out");
  expectEndedByInput(r, "cam1.mkv", work / "out");
}

TEST(BadInputEndToEnd, VideoOfAnotherSizeIsRefusedBeforeStart) {
  if (!haveFfmpeg()) GTEST_SKIP() << "ffmpeg not installed (tools/install-deps test)";
  TempDir work("alignd-bad");
  const fs::path v0 = work / "cam0.mkv", v1 = work / "small.mkv";
  ASSERT_TRUE(encode(flight() / "cam0", v0));
  ASSERT_TRUE(encode(flight() / "cam1", v1, "-vf scale=320:256"));
  expectRefused(replay(flight() / "calibration.yml", v0, v1, work / "out"), "320x256",
                work / "out");
}

TEST(BadInputEndToEnd, VideoOfAnotherPixelFormatIsReadAsMono) {
  if (!haveFfmpeg()) GTEST_SKIP() << "ffmpeg not installed (tools/install-deps test)";
  // A 16-bit RGB FFV1: OpenCV's FFmpeg reader hands out 8-bit BGR, which the
  // replay converts to mono (documented). It is accepted and aligned.
  TempDir work("alignd-bad");
  const fs::path v0 = work / "cam0.mkv", v1 = work / "rgb48.mkv";
  ASSERT_TRUE(encode(flight() / "cam0", v0));
  ASSERT_TRUE(encode(flight() / "cam1", v1, "-pix_fmt rgb48le"));
  const RunResult r = replay(flight() / "calibration.yml", v0, v1, work / "out");
  ASSERT_EQ(r.code, 0) << r.out << r.err;
  const auto s = test::sessions(work / "out");
  ASSERT_EQ(s.size(), 1u);
  const test::SessionCheck c = test::checkSession(*s.begin(), kWidth, kHeight);
  EXPECT_EQ(c.rows, static_cast<std::size_t>(kFrames));
}

fs::path copyCamera(const fs::path& from, const fs::path& to) {
  fs::create_directories(to);
  for (const auto& e : fs::directory_iterator(from))
    fs::copy_file(e.path(), to / e.path().filename());
  return to;
}

TEST(BadInputEndToEnd, ImageDirectoryWithAMissingFrameIsRefusedNamingTheTimestamps) {
  // Without the check every frame after the gap paired with the wrong one.
  TempDir work("alignd-bad");
  const fs::path cam1 = copyCamera(flight() / "cam1", work / "cam1");
  ASSERT_TRUE(fs::exists(cam1 / "timestamps.csv"));
  fs::remove(cam1 / "000012.png");
  expectRefused(replay(flight() / "calibration.yml", flight() / "cam0", cam1, work / "out"),
                "an image is missing", work / "out");
}

TEST(BadInputEndToEnd, ImageDirectoryWithACorruptFrameEndsNamingTheFile) {
  TempDir work("alignd-bad");
  const fs::path cam1 = copyCamera(flight() / "cam1", work / "cam1");
  std::ofstream(cam1 / "000010.png", std::ios::trunc) << "not a png";
  const RunResult r = replay(flight() / "calibration.yml", flight() / "cam0", cam1, work / "out");
  expectEndedByInput(r, "000010.png", work / "out");
  const auto rows = readIndex(*test::sessions(work / "out").begin() / "index.csv");
  ASSERT_TRUE(rows) << rows.message();
  EXPECT_EQ(rows->size(), 10u) << "the sets before the corrupt frame are stored";
}

// Calibration files the calibration fuzzer found (tests/fuzz/corpus): an
// opencv-matrix with a non-integer size made OpenCV allocate 16 GiB, and a
// parser exception other than cv::Exception ended alignd with std::terminate.
TEST(BadInputEndToEnd, CalibrationsFoundByTheFuzzerAreRefused) {
  const fs::path corpus = fs::path(ALIGND_SOURCE_DIR) / "tests/fuzz/corpus/calibration";
  for (const char* name : {"regress-rows-not-an-integer.yml", "regress-cols-not-an-integer.yml",
                           "regress-bad-alloc-in-parser.yml"}) {
    SCOPED_TRACE(name);
    TempDir work("alignd-bad");
    expectRefused(replay(corpus / name, flight() / "cam0", flight() / "cam1", work / "out"), name,
                  work / "out");
  }
}

}  // namespace
}  // namespace alignd
