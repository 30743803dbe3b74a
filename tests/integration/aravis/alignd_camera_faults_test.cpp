// The real alignd binary run on config/fake-gige.yaml, exactly as shipped
// (copied with its calibration into a temporary directory; --out and --socket
// on the command line), against two real arv-fake-gv-camera-0.8 processes on
// 127.0.0.1 and 127.0.0.2 in the test's network namespace. Camera faults
// (issue "Reliability", camera faults): a camera that stops answering without
// disconnecting (SIGSTOP, then SIGCONT), and one that delivers incomplete
// frames (--gvsp-lost-ratio). The health socket is read as alignctl reads it.
#include <signal.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <unistd.h>

#include <chrono>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "daemon/storage/session_writer.h"
#include "tests/integration/aravis/fake_gige_rig.h"
#include "tests/support/paths.h"
#include "tests/support/process.h"

namespace alignd {
namespace {

namespace fs = std::filesystem;
using namespace std::chrono_literals;
using nlohmann::json;
using test::eventually;
using test::FakeCamera;

const auto* const kEnvironment = ::testing::AddGlobalTestEnvironment(new test::FakeGigeEnvironment);

constexpr std::int64_t kPeriodNs = 200'000'000;  // fake-gige.yaml: software trigger at 5 Hz

// One request on the health socket; null when alignd does not answer.
json healthStatus(const fs::path& socketPath) {
  const int fd = socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
  if (fd < 0) return nullptr;
  sockaddr_un addr{};
  addr.sun_family = AF_UNIX;
  std::strncpy(addr.sun_path, socketPath.c_str(), sizeof addr.sun_path - 1);
  std::string line;
  if (connect(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr) == 0 &&
      ::write(fd, "status\n", 7) == 7) {
    char buf[4096];
    ssize_t n = 0;
    while (line.find('\n') == std::string::npos && (n = ::read(fd, buf, sizeof buf)) > 0) {
      line.append(buf, static_cast<std::size_t>(n));
    }
  }
  ::close(fd);
  if (line.find('\n') == std::string::npos) return nullptr;
  return json::parse(line, nullptr, /*allow_exceptions=*/false);
}

bool anyReasonHas(const json& status, const std::string& text) {
  if (!status.is_object() || !status["reasons"].is_array()) return false;
  for (const auto& r : status["reasons"]) {
    if (r.is_string() && r.get<std::string>().find(text) != std::string::npos) return true;
  }
  return false;
}

class ShippedFakeGigeConfig : public test::AligndRunFixture {
 protected:
  ShippedFakeGigeConfig() : AligndRunFixture("alignd-faults") {}

  void SetUp() override {
    (void)kEnvironment;
    if (!test::skipReason().empty()) GTEST_SKIP() << test::skipReason();
    const fs::path config = fs::path(ALIGND_SOURCE_DIR) / "config";
    // The files as shipped: the config names its calibration relative to itself.
    fs::copy_file(config / "fake-gige.yaml", dir_ / "fake-gige.yaml");
    fs::copy_file(config / "fake-gige-calibration.yml", dir_ / "fake-gige-calibration.yml");
    fs::create_directories(dir_ / "out");
    fs::create_directories(dir_ / "logs");
  }

  ::testing::AssertionResult startAlignd() {
    if (!alignd_.start({test::alignd(), "--config", (dir_ / "fake-gige.yaml").string(), "--out",
                        (dir_ / "out").string(), "--socket", socket().string()},
                       dir_ / "logs")) {
      return ::testing::AssertionFailure() << "cannot start alignd";
    }
    return ::testing::AssertionSuccess();
  }
  fs::path socket() const { return dir_ / "alignd.sock"; }
  json status() const { return healthStatus(socket()); }
};

TEST_F(ShippedFakeGigeConfig, RecordsAlignedPairsUntilSigintThenClosesTheSession) {
  FakeCamera cam0(test::kAddress0, "ALIGND0");
  FakeCamera cam1(test::kAddress1, "ALIGND1");
  ASSERT_TRUE(cam0.start());
  ASSERT_TRUE(cam1.start());
  ASSERT_TRUE(startAlignd());
  ASSERT_TRUE(eventually([&] { return rows() >= 25 || !alignd_.running(); }, 90s)) << alignd_.err();
  ASSERT_TRUE(alignd_.running()) << alignd_.out() << alignd_.err();
  const json s = status();
  ASSERT_TRUE(s.is_object()) << "no answer on " << socket();
  EXPECT_EQ(s["state"], "running") << s.dump();
  for (int c = 0; c < 2; ++c) {
    EXPECT_EQ(s["cameras"][c]["connected"], true) << s.dump();
    EXPECT_EQ(s["cameras"][c]["source_counters"]["connected"], 1) << s.dump();
  }
  ASSERT_EQ(interrupt(), 0) << alignd_.out() << alignd_.err();
  EXPECT_FALSE(fs::exists(socket()));
  const std::size_t sets = rows();
  EXPECT_GE(sets, 25u);
  checkIndex(kPeriodNs);
  EXPECT_NE(
      alignd_.out().find("sets: " + std::to_string(sets) + " paired, " + std::to_string(sets) +
                         " aligned, " + std::to_string(sets) + " written"),
      std::string::npos)
      << alignd_.out();
  // Every frame in a set or counted unmatched; unmatched only for a firing
  // the other camera missed (at most one in ten, see
  // AligndOnFakeCameras.PairsFiftySetsBySoftwareTriggerWithEveryFrameAccountedFor).
  for (int c = 0; c < 2; ++c) {
    const std::uint64_t unmatched = summaryCount(c, "unmatched");
    EXPECT_LE(unmatched, sets / 10) << alignd_.out();
    EXPECT_EQ(summaryCount(c, "frames"), sets + unmatched) << alignd_.out();
  }
}

// SIGSTOP: the process keeps its sockets but answers nothing (a hung camera
// firmware, a cable that still has link but no traffic).
TEST_F(ShippedFakeGigeConfig, ACameraThatStopsAnsweringIsReportedAndPairsResumeWhenItAnswers) {
  FakeCamera cam0(test::kAddress0, "ALIGND0");
  FakeCamera cam1(test::kAddress1, "ALIGND1");
  ASSERT_TRUE(cam0.start());
  ASSERT_TRUE(cam1.start());
  ASSERT_TRUE(startAlignd());
  ASSERT_TRUE(eventually([&] { return rows() >= 10 || !alignd_.running(); }, 90s)) << alignd_.err();
  cam1.signal(SIGSTOP);
  json s;
  ASSERT_TRUE(eventually(
      [&] {
        s = status();
        return s.is_object() && s["cameras"][1]["connected"] == false &&
               s["cameras"][1]["last_frame_age_s"].is_number() &&
               s["cameras"][1]["last_frame_age_s"].get<double>() > 3.0 &&
               s["state"] == "degraded" &&
               anyReasonHas(s, "camera 1 (aravis:127.0.0.2): not connected");
      },
      60s))
      << s.dump() << alignd_.err();
  EXPECT_EQ(s["cameras"][0]["connected"], true) << s.dump();
  EXPECT_TRUE(alignd_.running());
  const std::size_t before = rows();

  cam1.signal(SIGCONT);
  ASSERT_TRUE(eventually([&] { return rows() >= before + 10 || !alignd_.running(); }, 90s))
      << status().dump() << alignd_.err();
  ASSERT_TRUE(alignd_.running()) << alignd_.err();
  // Once the drops of the silent time leave the 10 s window: running again.
  ASSERT_TRUE(eventually(
      [&] {
        s = status();
        return s.is_object() && s["state"] == "running";
      },
      60s))
      << s.dump();
  EXPECT_EQ(s["cameras"][1]["connected"], true) << s.dump();
  EXPECT_EQ(s["cameras"][1]["source_counters"]["connection_lost"], 1) << s.dump();
  EXPECT_EQ(s["cameras"][1]["source_counters"]["reconnects"], 1) << s.dump();
  EXPECT_TRUE(alignd_.err().find("aravis:127.0.0.2: reconnected") != std::string::npos)
      << alignd_.err();
  ASSERT_EQ(interrupt(), 0) << alignd_.out() << alignd_.err();
  checkIndex(kPeriodNs);
  // Camera 0's frames of the silent time found no partner, and were counted.
  EXPECT_GT(summaryCount(0, "unmatched"), 0u) << alignd_.out();
}

// 5 of every 1000 GVSP packets of camera 1 are never sent (about 190 packets a
// frame: most frames lose one); the fake camera does not resend, so they stay
// incomplete.
TEST_F(ShippedFakeGigeConfig, IncompleteFramesAreCountedReportedAndNeverAligned) {
  FakeCamera cam0(test::kAddress0, "ALIGND0");
  FakeCamera cam1(test::kAddress1, "ALIGND1", /*lostPerThousand=*/5);
  ASSERT_TRUE(cam0.start());
  ASSERT_TRUE(cam1.start());
  ASSERT_TRUE(startAlignd());
  json s;
  ASSERT_TRUE(eventually(
      [&] {
        s = status();
        return s.is_object() && s["cameras"][1]["dropped"]["incomplete"].is_number() &&
               s["cameras"][1]["dropped"]["incomplete"].get<std::uint64_t>() >= 5 &&
               s["state"] == "degraded" && anyReasonHas(s, "incomplete frames dropped");
      },
      90s))
      << s.dump() << alignd_.err();
  EXPECT_EQ(s["cameras"][0]["dropped"]["incomplete"], 0) << s.dump();
  EXPECT_EQ(s["cameras"][1]["connected"], true) << s.dump();
  // The complete frames still pair.
  ASSERT_TRUE(eventually([&] { return rows() >= 10 || !alignd_.running(); }, 120s))
      << status().dump() << alignd_.err();
  ASSERT_TRUE(alignd_.running());
  s = status();
  const std::uint64_t incomplete = s["cameras"][1]["dropped"]["incomplete"].get<std::uint64_t>();
  // With packet resend on (the default), a frame whose packets never come is
  // dropped as missing packets or, waiting for the resend, as timed out.
  const json& counters = s["cameras"][1]["source_counters"];
  EXPECT_EQ(incomplete, counters["drop_missing_packets"].get<std::uint64_t>() +
                            counters["drop_timeout"].get<std::uint64_t>())
      << s.dump();
  EXPECT_GT(counters["stream_missing_packets"].get<std::uint64_t>(), 0u) << s.dump();
  ASSERT_EQ(interrupt(), 0) << alignd_.out() << alignd_.err();
  checkIndex(kPeriodNs);
  // Camera 1 delivered only whole frames, each paired; camera 0's partners of
  // the dropped ones are unmatched.
  const std::size_t sets = rows();
  EXPECT_EQ(summaryCount(1, "frames"), sets) << alignd_.out();
  EXPECT_EQ(summaryCount(1, "unmatched"), 0u) << alignd_.out();
  EXPECT_GT(summaryCount(0, "unmatched"), 0u) << alignd_.out();
}

// libfaketime's thread-safe preload library, where Debian's faketime package
// puts it ("" when it is not installed).
std::string libfaketime() {
  for (const char* dir : {"/usr/lib/x86_64-linux-gnu", "/usr/lib/aarch64-linux-gnu", "/usr/lib"}) {
    const fs::path p = fs::path(dir) / "faketime" / "libfaketimeMT.so.1";
    if (fs::exists(p)) return p.string();
  }
  return {};
}

// Writes libfaketime's offset file in one rename, so that the camera never
// reads half of it.
void setCameraClockOffset(const fs::path& file, const std::string& offset) {
  const fs::path tmp = file.string() + ".new";
  std::ofstream(tmp) << offset << "\n";
  fs::rename(tmp, file);
}

// A camera whose clock jumps. Camera 1 runs under libfaketime (Debian's
// faketime package), which moves the wall clock of that process only: the
// fake camera stamps its frames with its wall clock, so its timestamps jump
// by the offset written to the file, forwards and back again, while it keeps
// streaming. The shipped config with the cameras in free run at 5 FPS: with a
// software trigger the simulator (0.8.26) stops answering once its wall clock
// steps back, which would test the reconnection instead. The steps are whole
// frame periods (0.8 s), so both cameras keep exposing at the same instants
// and a pair is still a pair; alignd counts each jump on that camera alone,
// says so in the log, and goes on pairing by host time.
TEST_F(ShippedFakeGigeConfig, ACameraClockThatJumpsIsCountedAndPairingGoesOn) {
  const std::string preload = libfaketime();
  ASSERT_FALSE(preload.empty()) << "libfaketimeMT.so.1 not found: tools/install-deps installs "
                                   "the faketime package";
  {
    std::ifstream in(dir_ / "fake-gige.yaml");
    std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    const std::string software = "trigger: {mode: software, rate: 5}";
    for (std::size_t at = text.find(software); at != std::string::npos;
         at = text.find(software, at)) {
      text.replace(at, software.size(), "trigger: {mode: free_run}\n      frame_rate: 5");
    }
    ASSERT_EQ(text.find("mode: software"), std::string::npos);
    std::ofstream(dir_ / "fake-gige.yaml") << text;
  }
  const fs::path clockFile = dir_ / "camera1-clock-offset";
  setCameraClockOffset(clockFile, "+0");
  FakeCamera cam0(test::kAddress0, "ALIGND0");
  FakeCamera cam1(test::kAddress1, "ALIGND1");
  cam1.addEnvironment("LD_PRELOAD=" + preload);
  cam1.addEnvironment("FAKETIME_TIMESTAMP_FILE=" + clockFile.string());
  cam1.addEnvironment("FAKETIME_NO_CACHE=1");
  cam1.addEnvironment("FAKETIME_DONT_FAKE_MONOTONIC=1");
  ASSERT_TRUE(cam0.start());
  ASSERT_TRUE(cam1.start());
  ASSERT_TRUE(startAlignd());
  ASSERT_TRUE(eventually([&] { return rows() >= 10 || !alignd_.running(); }, 90s)) << alignd_.err();
  ASSERT_TRUE(alignd_.running()) << alignd_.err();

  auto counter = [&](const json& st, int camera, const char* name) -> std::uint64_t {
    const json& v = st["cameras"][camera]["source_counters"][name];
    return v.is_number() ? v.get<std::uint64_t>() : 0;
  };
  json s;
  // 0.8 s forwards... (measured as the camera-time step less the host-time
  // step between two frames: a frame received late on a loaded machine moves
  // it by its delay, so within 300 ms, not 0 nor twice the step.)
  setCameraClockOffset(clockFile, "+0.8");
  ASSERT_TRUE(eventually(
      [&] {
        s = status();
        return s.is_object() && counter(s, 1, "clock_jumps") >= 1;
      },
      60s))
      << s.dump() << alignd_.err();
  EXPECT_EQ(counter(s, 1, "clock_jumps_backward"), 0u) << s.dump();
  EXPECT_NEAR(static_cast<double>(counter(s, 1, "last_clock_jump_abs_ms")), 800.0, 300.0)
      << s.dump();
  std::size_t before = rows();
  ASSERT_TRUE(eventually([&] { return rows() >= before + 10 || !alignd_.running(); }, 90s))
      << status().dump() << alignd_.err();
  // ... and back.
  setCameraClockOffset(clockFile, "+0");
  ASSERT_TRUE(eventually(
      [&] {
        s = status();
        return s.is_object() && counter(s, 1, "clock_jumps_backward") >= 1;
      },
      60s))
      << s.dump() << alignd_.err();
  EXPECT_NEAR(static_cast<double>(counter(s, 1, "last_clock_jump_abs_ms")), 800.0, 300.0)
      << s.dump();
  before = rows();
  ASSERT_TRUE(eventually([&] { return rows() >= before + 10 || !alignd_.running(); }, 90s))
      << status().dump() << alignd_.err();
  ASSERT_TRUE(alignd_.running()) << alignd_.err();

  s = status();
  EXPECT_EQ(counter(s, 1, "clock_jumps"), 2u) << s.dump();
  EXPECT_EQ(counter(s, 0, "clock_jumps"), 0u) << s.dump();
  EXPECT_EQ(s["cameras"][1]["connected"], true) << s.dump();
  EXPECT_NE(alignd_.err().find("aravis:127.0.0.2: the camera's clock jumped +0."),
            std::string::npos)
      << alignd_.err();
  EXPECT_NE(alignd_.err().find("aravis:127.0.0.2: the camera's clock jumped -0."),
            std::string::npos)
      << alignd_.err();
  // Every set still holds two frames of one instant. (In free run the
  // simulator's frame intervals wander between 100 and 300 ms, so some frames
  // find no partner with or without a jump: the unmatched count is not what
  // is tested here; that pairs go on after each jump is.)
  ASSERT_EQ(interrupt(), 0) << alignd_.out() << alignd_.err();
  checkIndex(kPeriodNs);
}

// The `trigger:` section is built and opened before any camera: a chip that
// does not exist stops alignd at start (exit 2) with a message naming it,
// before the cameras (which need not exist here) are tried.
TEST(AligndTrigger, ATriggerThatCannotBeOpenedStopsTheStartAndNamesIt) {
  test::TempDir dir("alignd-trigger");
  const fs::path config = fs::path(ALIGND_SOURCE_DIR) / "config";
  fs::copy_file(config / "fake-gige-calibration.yml", dir / "fake-gige-calibration.yml");
  {
    std::ifstream in(config / "fake-gige.yaml");
    std::ofstream out(dir / "fake-gige.yaml");
    out << in.rdbuf() << "\ntrigger: {mode: master, chip: /dev/no-such-gpiochip, line: 3}\n";
  }
  const test::RunResult r =
      test::run({test::alignd(), "--config", (dir / "fake-gige.yaml").string(), "--out",
                 (dir / "out").string(), "--socket", (dir / "alignd.sock").string()},
                60s);
#ifdef ALIGND_TEST_HAVE_GPIO
  EXPECT_EQ(r.code, 2) << r.out << r.err;
  EXPECT_NE(r.err.find("trigger: "), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("/dev/no-such-gpiochip"), std::string::npos) << r.err;
  EXPECT_EQ(r.err.find("aravis:"), std::string::npos) << "a camera was tried first: " << r.err;
#else
  EXPECT_EQ(r.code, 2) << r.out << r.err;
  EXPECT_NE(r.err.find("no GPIO trigger"), std::string::npos) << r.err;
#endif
}

}  // namespace
}  // namespace alignd
