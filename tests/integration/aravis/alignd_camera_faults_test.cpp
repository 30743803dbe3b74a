// The real alignd binary run on config/fake-gige.yaml, exactly as shipped
// (copied with its calibration into a temporary directory; --out and --socket
// on the command line), against two real arv-fake-gv-camera-0.8 processes on
// 127.0.0.1 and 127.0.0.2 in the test's network namespace. Camera faults
// (issue "Reliability", camera faults): a camera that stops answering without
// disconnecting (SIGSTOP, then SIGCONT), and one that delivers incomplete
// frames (--gvsp-lost-ratio). The health socket is read as alignctl reads it.
#include <arpa/inet.h>
#include <netinet/in.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/time.h>
#include <sys/un.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>
#include <thread>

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

// One GVCP READREG_CMD (GigE Vision 2.0, 16.7.1: key 0x42, flag "ack
// required", command 0x0080, length 4, request id; the ack carries command
// 0x0081 and the value) to the camera's control port, from a socket of the
// test's own; -1 when it does not answer within a second. A read does not
// touch the camera's control privilege.
std::int64_t readBootstrapRegister(const char* address, std::uint32_t reg) {
  const int fd = socket(AF_INET, SOCK_DGRAM | SOCK_CLOEXEC, 0);
  if (fd < 0) return -1;
  sockaddr_in camera{};
  camera.sin_family = AF_INET;
  camera.sin_port = htons(3956);
  inet_pton(AF_INET, address, &camera.sin_addr);
  const timeval wait{1, 0};
  setsockopt(fd, SOL_SOCKET, SO_RCVTIMEO, &wait, sizeof wait);
  const std::uint8_t cmd[12] = {0x42,
                                0x01,
                                0x00,
                                0x80,
                                0x00,
                                0x04,
                                0x12,
                                0x34,
                                static_cast<std::uint8_t>(reg >> 24),
                                static_cast<std::uint8_t>(reg >> 16),
                                static_cast<std::uint8_t>(reg >> 8),
                                static_cast<std::uint8_t>(reg)};
  std::int64_t value = -1;
  std::uint8_t ack[64];
  if (sendto(fd, cmd, sizeof cmd, 0, reinterpret_cast<sockaddr*>(&camera), sizeof camera) ==
          static_cast<ssize_t>(sizeof cmd) &&
      recv(fd, ack, sizeof ack, 0) >= 12 && ack[2] == 0x00 && ack[3] == 0x81 && ack[6] == 0x12 &&
      ack[7] == 0x34) {
    value = (std::int64_t{ack[8]} << 24) | (std::int64_t{ack[9]} << 16) |
            (std::int64_t{ack[10]} << 8) | std::int64_t{ack[11]};
  }
  ::close(fd);
  return value;
}

// Frame sets in the index of the session under `out` (0 while there is none).
std::size_t rowsUnder(const fs::path& out) {
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(out, ec)) {
    if (!e.is_directory() || !fs::exists(e.path() / "index.csv")) continue;
    auto r = readIndex(e.path() / "index.csv");
    return r ? r->size() : 0;
  }
  return 0;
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

// A watchdog restart or a crash: alignd is killed while it streams (SIGKILL;
// SIGABRT, as systemd's watchdog sends) and a new one starts on the cameras,
// which kept running: at once, and after the heartbeat timeout (systemd's
// RestartSec, or a slow start). The dead process holds each camera's control
// privilege until the camera misses its heartbeat for the heartbeat timeout
// (bootstrap register 0x0938, read here from the camera), and its acquisition
// runs on towards the dead process's port. The new alignd must wait for the
// privilege, take it, restart the stream to itself and write sets within the
// heartbeat timeout plus kStartMargin. Before the fix it exited at start
// ("Controller privilege required for streaming control") when started at
// once, and got no frame at all when started after the timeout.
TEST_F(ShippedFakeGigeConfig, AKilledAligndIsFollowedByOneThatGetsFramesWithinTheHeartbeatTimeout) {
  FakeCamera cam0(test::kAddress0, "ALIGND0");
  FakeCamera cam1(test::kAddress1, "ALIGND1");
  ASSERT_TRUE(cam0.start());
  ASSERT_TRUE(cam1.start());
  const std::int64_t heartbeat0 = readBootstrapRegister(test::kAddress0, 0x0938);
  const std::int64_t heartbeat1 = readBootstrapRegister(test::kAddress1, 0x0938);
  ASSERT_GT(heartbeat0, 0) << "camera 0 did not answer a read of its heartbeat timeout";
  ASSERT_GT(heartbeat1, 0) << "camera 1 did not answer a read of its heartbeat timeout";
  const auto heartbeat = std::chrono::milliseconds(std::max(heartbeat0, heartbeat1));
  // From the kill (or the later start) to three sets written, beyond the
  // heartbeat timeout: one more request for the privilege, alignd's start,
  // the stream set up again, three firings at 5 Hz paired and written.
  // Measured in 8 runs at a load average of 8-12: started at once, 3605-4396
  // ms from the kill (at most 1.4 s beyond the 3 s timeout); started 4 s
  // after, 4845-5427 ms. The margin is 4x the most seen beyond the timeout.
  constexpr auto kStartMargin = std::chrono::seconds(6);

  ASSERT_TRUE(startAlignd());
  ASSERT_TRUE(eventually([&] { return rows() >= 5 || !alignd_.running(); }, 90s)) << alignd_.err();
  ASSERT_TRUE(alignd_.running()) << alignd_.err();
  struct Round {
    int signal;
    std::chrono::milliseconds startAfter;
  };
  const Round rounds[] = {{SIGKILL, 0ms}, {SIGABRT, 0ms}, {SIGABRT, heartbeat + 1s}};
  test::Process successors[std::size(rounds)];
  test::Process* previous = &alignd_;
  for (std::size_t r = 0; r < std::size(rounds); ++r) {
    const Round& round = rounds[r];
    const std::string what = std::string(strsignal(round.signal)) + ", next alignd started " +
                             std::to_string(round.startAfter.count()) + " ms after";
    SCOPED_TRACE(what);
    previous->signal(round.signal);
    ASSERT_EQ(previous->wait(10s), 128 + round.signal);
    const auto killed = std::chrono::steady_clock::now();
    std::this_thread::sleep_for(round.startAfter);
    const fs::path out = dir_ / ("out-" + std::to_string(r));
    const fs::path logs = dir_ / ("logs-" + std::to_string(r));
    fs::create_directories(out);
    fs::create_directories(logs);
    test::Process& next = successors[r];
    ASSERT_TRUE(next.start({test::alignd(), "--config", (dir_ / "fake-gige.yaml").string(), "--out",
                            out.string(), "--socket", socket().string()},
                           logs));
    const bool written =
        eventually([&] { return rowsUnder(out) >= 3 || !next.running(); }, 60s) && next.running();
    const auto took = std::chrono::duration_cast<std::chrono::milliseconds>(
        std::chrono::steady_clock::now() - killed);
    const auto bound = std::max(heartbeat, round.startAfter) + kStartMargin;
    const bool waited =
        next.err().find("control privilege taken after waiting") != std::string::npos;
    std::printf("%s: 3 sets written %lld ms after the kill (bound %lld ms)%s\n", what.c_str(),
                static_cast<long long>(took.count()), static_cast<long long>(bound.count()),
                waited ? "; it waited for the control privilege" : "");
    ASSERT_TRUE(written) << rowsUnder(out) << " sets; " << next.err();
    EXPECT_LE(took, bound) << next.err();
    previous = &next;
  }
  previous->signal(SIGINT);
  EXPECT_EQ(previous->wait(60s), 0) << previous->err();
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
