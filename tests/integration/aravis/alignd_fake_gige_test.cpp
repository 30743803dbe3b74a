// End to end: the real alignd binary, configured with two aravis sources,
// against two real arv-fake-gv-camera-0.8 processes on 127.0.0.1 and
// 127.0.0.2 (software trigger at 5 FPS), writing a session on the real
// filesystem; stopped with SIGINT as systemd or a person would.
#include <signal.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>

#include "daemon/storage/session_writer.h"
#include "tests/integration/aravis/fake_gige_rig.h"
#include "tests/support/process.h"

namespace alignd {
namespace {

namespace fs = std::filesystem;
using namespace std::chrono_literals;
using test::eventually;
using test::FakeCamera;

const auto* const kEnvironment = ::testing::AddGlobalTestEnvironment(new test::FakeGigeEnvironment);

constexpr std::int64_t kPeriodNs = 200'000'000;  // 5 FPS

// A calibration for the fake camera's 512x512 images: two parallel cameras,
// 10 cm apart, f = 600 px, no distortion (OpenCV stereo_calib names).
void writeCalibration(const fs::path& path) {
  std::ofstream out(path);
  out << "%YAML:1.0\n---\nimage_width: 512\nimage_height: 512\n";
  for (const char* m : {"M1", "M2"}) {
    out << m << ": !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n"
        << "   data: [ 600., 0., 256., 0., 600., 256., 0., 0., 1. ]\n";
  }
  for (const char* d : {"D1", "D2"}) {
    out << d << ": !!opencv-matrix\n   rows: 1\n   cols: 5\n   dt: d\n"
        << "   data: [ 0., 0., 0., 0., 0. ]\n";
  }
  out << "R: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n"
      << "   data: [ 1., 0., 0., 0., 1., 0., 0., 0., 1. ]\n"
      << "T: !!opencv-matrix\n   rows: 3\n   cols: 1\n   dt: d\n   data: [ -0.1, 0., 0. ]\n";
}

void writeConfig(const fs::path& path, const fs::path& socket) {
  std::ofstream out(path);
  out << "calibration: calibration.yml\n"
         "cameras:\n";
  for (const char* address : {test::kAddress0, test::kAddress1}) {
    out << "  - source: aravis\n"
           "    aravis:\n"
           "      address: "
        << address
        << "\n"
           "      region: {width: 512, height: 512}\n"
           "      trigger: {mode: software, rate: 5}\n"
           "      reconnect: {initial_ms: 200, max_ms: 1000}\n";
  }
  out << "disparity: {mode: fixed, px: 4}\n"
         "storage: {format: pgm}\n"
         "health: {socket: "
      << socket.string() << "}\n";
}

class AligndOnFakeCameras : public test::AligndRunFixture {
 protected:
  AligndOnFakeCameras() : AligndRunFixture("alignd-gige") {}

  void SetUp() override {
    (void)kEnvironment;
    if (!test::skipReason().empty()) GTEST_SKIP() << test::skipReason();
    ASSERT_TRUE(cam0_.start());
    ASSERT_TRUE(cam1_.start());
    writeCalibration(dir_ / "calibration.yml");
    writeConfig(dir_ / "alignd.yaml", dir_ / "alignd.sock");
    fs::create_directories(dir_ / "out");
    fs::create_directories(dir_ / "logs");
    ASSERT_TRUE(alignd_.start({test::alignd(), "--config", (dir_ / "alignd.yaml").string(), "--out",
                               (dir_ / "out").string()},
                              dir_ / "logs"));
  }

  FakeCamera cam0_{test::kAddress0, "ALIGND0"};
  FakeCamera cam1_{test::kAddress1, "ALIGND1"};
};

// Every frame is in a set or counted unmatched. A frame goes unmatched only
// when the other camera missed that firing: the fake camera looks at its
// trigger register every 40 ms, and on a loaded machine it misses one now
// and then (tests/integration/aravis/aravis_source_test.cpp checks each such
// miss against the camera's trigger_skipped count); more than one in ten
// would be a pairing fault, as would a frame in no set and not counted.
TEST_F(AligndOnFakeCameras, PairsFiftySetsBySoftwareTriggerWithEveryFrameAccountedFor) {
  ASSERT_TRUE(eventually([&] { return rows() >= 50 || !alignd_.running(); }, 90s)) << alignd_.err();
  ASSERT_TRUE(alignd_.running()) << alignd_.out() << alignd_.err();
  ASSERT_EQ(interrupt(), 0) << alignd_.out() << alignd_.err();
  EXPECT_GE(rows(), 50u);
  checkIndex(kPeriodNs);
  const std::uint64_t sets = rows();
  for (int c = 0; c < 2; ++c) {
    const std::uint64_t unmatched = summaryCount(c, "unmatched");
    EXPECT_LE(unmatched, sets / 10) << alignd_.out();
    EXPECT_EQ(summaryCount(c, "frames"), sets + unmatched) << alignd_.out();
  }
}

TEST_F(AligndOnFakeCameras, ALostCameraIsReportedAndItsPairsComeBackWithoutARestart) {
  ASSERT_TRUE(eventually([&] { return rows() >= 10 || !alignd_.running(); }, 90s)) << alignd_.err();
  cam1_.kill(SIGKILL);
  ASSERT_TRUE(eventually(
      [&] { return alignd_.err().find("aravis:127.0.0.2: camera lost") != std::string::npos; },
      30s))
      << alignd_.err();
  EXPECT_TRUE(alignd_.running());
  const std::size_t before = rows();

  ASSERT_TRUE(cam1_.start());
  ASSERT_TRUE(eventually(
      [&] { return alignd_.err().find("aravis:127.0.0.2: reconnected") != std::string::npos; },
      60s))
      << alignd_.err();
  ASSERT_TRUE(eventually([&] { return rows() >= before + 10; }, 60s)) << alignd_.err();
  ASSERT_TRUE(alignd_.running());
  ASSERT_EQ(interrupt(), 0) << alignd_.out() << alignd_.err();
  checkIndex(kPeriodNs);
  // Camera 0's frames while camera 1 was away found no partner.
  EXPECT_GT(summaryCount(0, "unmatched"), 0u) << alignd_.out();
}

}  // namespace
}  // namespace alignd
