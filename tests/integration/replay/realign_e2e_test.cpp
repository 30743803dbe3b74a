// End to end: nothing lost to a bad alignment. The real alignd binary replays a
// climbing flight made by the real simulator with --store-raw (once with a
// fixed disparity, once tracked so that the disparity changes mid-session),
// then `alignd replay --session` re-aligns each recorded session from its raw
// frames, calibration copy and recorded disparities; every aligned file of the
// new session must equal the recorded one byte for byte, and the index rows
// must agree. The error cases run the same binary on broken copies.

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include <cstdlib>

#include <nlohmann/json.hpp>

#include "daemon/align/calibration.h"
#include "daemon/align/rig_aligner.h"
#include "daemon/storage/session_writer.h"
#include "tests/support/process.h"

namespace alignd {
namespace {

namespace fs = std::filesystem;
using test::run;
using test::RunResult;
using test::TempDir;

constexpr int kFrames = 20;

// The tracking test's flight (same arguments: the cache is shared).
fs::path climbingFlight() {
  static const fs::path dir =
      test::cachedFlight({"--frames", std::to_string(kFrames), "--climb", "70:90", "--width", "640",
                          "--height", "512", "--noise", "1", "--seed", "5"});
  return dir;
}

fs::path record(const fs::path& out, const std::vector<std::string>& extra) {
  const fs::path f = climbingFlight();
  std::vector<std::string> args = {test::alignd(),  "replay",
                                   "--calibration", (f / "calibration.yml").string(),
                                   "--camera",      (f / "cam0").string(),
                                   "--camera",      (f / "cam1").string(),
                                   "--out",         out.string(),
                                   "--min-free-mb", "0",
                                   "--store-raw"};
  args.insert(args.end(), extra.begin(), extra.end());
  const RunResult r = run(args);
  EXPECT_EQ(r.code, 0) << r.out << r.err;
  return test::sessionFromOutput(r.out);
}

RunResult realign(const fs::path& session, const fs::path& out) {
  return run({test::alignd(), "replay", "--session", session.string(), "--out", out.string(),
              "--min-free-mb", "0"});
}

std::vector<IndexRow> rowsOf(const fs::path& session) {
  auto rows = readIndex(session / "index.csv");
  EXPECT_TRUE(rows) << rows.message();
  return rows ? rows.value() : std::vector<IndexRow>{};
}

// Re-aligns `session` and compares the result with it.
void expectReproduced(const fs::path& session, const fs::path& out) {
  const std::vector<IndexRow> recorded = rowsOf(session);
  ASSERT_EQ(recorded.size(), static_cast<std::size_t>(kFrames));
  const RunResult r = realign(session, out);
  ASSERT_EQ(r.code, 0) << r.out << r.err;
  const fs::path again = test::sessionFromOutput(r.out);
  ASSERT_FALSE(again.empty()) << r.out;
  ASSERT_NE(again, session);
  const std::vector<IndexRow> rows = rowsOf(again);
  ASSERT_EQ(rows.size(), recorded.size());
  for (std::size_t k = 0; k < rows.size(); ++k) {
    const IndexRow& a = recorded[k];
    const IndexRow& b = rows[k];
    EXPECT_EQ(b.seq, a.seq);
    EXPECT_EQ(b.timestampsNs, a.timestampsNs) << "seq " << a.seq;
    EXPECT_EQ(b.disparityPx, a.disparityPx) << "seq " << a.seq;
    EXPECT_EQ(b.disparitySource, a.disparitySource) << "seq " << a.seq;
    EXPECT_EQ(b.ssim, a.ssim) << "seq " << a.seq;
    EXPECT_EQ(b.lowQuality, a.lowQuality) << "seq " << a.seq;
    ASSERT_EQ(b.files, a.files) << "seq " << a.seq;
    for (const std::string& name : a.files) {
      const std::string original = test::readFile(session / name);
      ASSERT_FALSE(original.empty()) << (session / name);
      EXPECT_TRUE(original == test::readFile(again / name))
          << name << " differs between " << session << " and " << again;
    }
  }
}

TEST(RealignEndToEnd, FixedDisparitySessionIsReproducedBitForBit) {
  TempDir out("alignd-realign");
  const fs::path session = record(out / "rec", {"--fast", "--disparity", "15", "--format", "png"});
  ASSERT_FALSE(session.empty());
  const std::vector<IndexRow> rows = rowsOf(session);
  ASSERT_FALSE(rows.empty());
  EXPECT_EQ(rows.front().rawFiles.at(0), "raw/cam0/000000.png");
  expectReproduced(session, out / "again");
}

TEST(RealignEndToEnd, TrackedDisparitySessionIsReproducedBitForBit) {
  TempDir out("alignd-realign");
  // Paced at half the recorded rate: with --fast a sanitizer build on a
  // loaded machine ended the 20 sets before the first new map landed.
  const fs::path session =
      record(out / "rec", {"--rate", "2.5", "--disparity", "auto", "--start-disparity", "15"});
  ASSERT_FALSE(session.empty());
  // The disparity must really change mid-session, or this proves nothing more
  // than the fixed case.
  std::set<double> values;
  for (const IndexRow& row : rowsOf(session)) values.insert(row.disparityExact.value_or(-1));
  ASSERT_GE(values.size(), 2u) << "the tracker never changed the disparity";
  EXPECT_EQ(values.count(-1), 0u) << "a row without disparity_exact";
  expectReproduced(session, out / "again");
}

TEST(RealignEndToEnd, SessionsThatCannotBeRealignedAreRefusedNamingTheCause) {
  TempDir out("alignd-realign");
  const fs::path session = record(out / "rec", {"--fast", "--disparity", "15"});
  ASSERT_FALSE(session.empty());

  // A session recorded without raw frames: exit 2, the directory and the reason.
  const RunResult plain =
      run({test::alignd(), "replay", "--calibration",
           (climbingFlight() / "calibration.yml").string(), "--camera",
           (climbingFlight() / "cam0").string(), "--camera", (climbingFlight() / "cam1").string(),
           "--out", (out / "plain").string(), "--fast", "--min-free-mb", "0"});
  ASSERT_EQ(plain.code, 0) << plain.err;
  const fs::path plainSession = test::sessionFromOutput(plain.out);
  RunResult r = realign(plainSession, out / "x");
  EXPECT_EQ(r.code, 2) << r.out << r.err;
  EXPECT_NE(r.err.find(plainSession.string()), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("without raw frames"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(out / "x")) << "nothing is written for a refused session";

  // A raw file missing: exit 2, the file named, nothing written.
  const fs::path broken = out / "broken";
  fs::copy(session, broken, fs::copy_options::recursive);
  fs::remove(broken / "raw/cam1/000007.pgm");
  r = realign(broken, out / "y");
  EXPECT_EQ(r.code, 2) << r.out << r.err;
  EXPECT_NE(r.err.find((broken / "raw/cam1/000007.pgm").string()), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(out / "y"));

  // A raw file that is there but corrupt: found when it is read, exit 1, named.
  std::ofstream(broken / "raw/cam1/000007.pgm") << "P5\n640 512\n255\ntruncated";
  r = realign(broken, out / "z");
  EXPECT_EQ(r.code, 1) << r.out << r.err;
  EXPECT_NE(r.err.find((broken / "raw/cam1/000007.pgm").string()), std::string::npos) << r.err;

  // --session takes everything from the session.
  r = run({test::alignd(), "replay", "--session", session.string(), "--out", (out / "w").string(),
           "--disparity", "3"});
  EXPECT_EQ(r.code, 2) << r.out << r.err;
  EXPECT_NE(r.err.find("--session"), std::string::npos) << r.err;
}

}  // namespace
}  // namespace alignd

namespace alignd {
namespace {

// The service's path: a config with each camera's metadata fields and
// storage.format tiff. The TIFF frames carry them (read back by exiftool, the
// focal length from the rectified camera matrix and the pixel pitch), and
// `alignd replay --session` reproduces those files, metadata and all, byte for
// byte.
TEST(RealignEndToEnd, TiffMetadataFromTheConfigIsReproducedBitForBit) {
  if (std::system("exiftool -ver >/dev/null 2>&1") != 0) {
    GTEST_SKIP() << "exiftool not installed (tools/install-deps test)";
  }
  TempDir out("alignd-realign");
  const fs::path f = climbingFlight();
  const fs::path config = out / "alignd.yaml";
  {
    std::ofstream c(config);
    c << "calibration: " << (f / "calibration.yml").string() << "\n"
      << "cameras:\n"
      << "  - {source: replay, make: Example Optics, model: NIR-1280, band: NIR850,\n"
      << "     wavelength_nm: 850, pixel_pitch_um: 4.8,\n"
      << "     replay: {path: " << (f / "cam0").string() << ", fast: true}}\n"
      << "  - {source: replay, make: Example Optics, model: NIR-1280, band: NIR940,\n"
      << "     wavelength_nm: 940, pixel_pitch_um: 4.8,\n"
      << "     replay: {path: " << (f / "cam1").string() << ", fast: true}}\n"
      << "rig: {name: test-rig}\n"
      << "disparity: {mode: fixed, px: 15}\n"
      << "storage: {root: " << (out / "rec").string()
      << ", format: tiff, min_free_mb: 0, raw: {enabled: true, format: pgm}}\n"
      << "health: {socket: " << (out / "alignd.sock").string() << "}\n";
  }
  const RunResult r = run({test::alignd(), "--config", config.string()});
  ASSERT_EQ(r.code, 0) << r.out << r.err;
  const fs::path session = test::sessionFromOutput(r.out);
  ASSERT_FALSE(session.empty()) << r.out;

  auto calibration = loadCalibration((f / "calibration.yml").string());
  ASSERT_TRUE(calibration) << calibration.message();
  auto aligner = RigAligner::create(calibration.value());
  ASSERT_TRUE(aligner) << aligner.message();
  for (int c = 0; c < 2; ++c) {
    const fs::path file = session / ("cam" + std::to_string(c)) / "000003.tif";
    const RunResult e = run({"/usr/bin/exiftool", "-j", "-n", "-G1", file.string()});
    ASSERT_EQ(e.code, 0) << e.err;
    const auto j = nlohmann::json::parse(e.out, nullptr, false);
    ASSERT_TRUE(j.is_array() && j.size() == 1) << e.out;
    const nlohmann::json& t = j[0];
    SCOPED_TRACE(t.dump(1));
    EXPECT_EQ(t.value("IFD0:Make", std::string()), "Example Optics");
    EXPECT_EQ(t.value("XMP-Camera:BandName", std::string()), c == 0 ? "NIR850" : "NIR940");
    EXPECT_EQ(t.value("XMP-Camera:RigName", std::string()), "test-rig");
    EXPECT_EQ(t.value("XMP-Camera:RigCameraIndex", -1), c);
    const cv::Matx33d k = aligner->newCamera(c);
    EXPECT_NEAR(t.value("ExifIFD:FocalLength", 0.0), k(0, 0) * 4.8e-3, 1e-4);
    EXPECT_NEAR(t.value("ExifIFD:FocalPlaneXResolution", 0.0), 10000.0 / 4.8, 1e-3);
    // The set's time: the reference camera's frame time, as the index has it.
    const std::vector<IndexRow> rows = rowsOf(session);
    ASSERT_GT(rows.size(), 3u);
    const std::int64_t ns = rows[3].timestampsNs.at(0);
    char sub[16];
    std::snprintf(sub, sizeof sub, "%06lld", static_cast<long long>((ns % 1000000000) / 1000));
    EXPECT_EQ(std::to_string(t.value("ExifIFD:SubSecTimeOriginal", -1)),
              std::to_string(std::atoll(sub)));
  }
  expectReproduced(session, out / "again");
}

}  // namespace
}  // namespace alignd
