// The test plays systemd's part: its own NOTIFY_SOCKET (a datagram socket)
// and WATCHDOG_USEC for the built alignd, which replays a flight whose
// recorded timestamps have a 6 s hole: the sources deliver nothing for 6 s,
// as stalled cameras would.
#include <poll.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <cstring>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "tests/integration/health/daemon_support.h"

namespace alignd {
namespace {

using TempDir = test::SocketTempDir;

// A bound AF_UNIX datagram socket: what systemd listens on.
class NotifySocket {
 public:
  explicit NotifySocket(const std::filesystem::path& path) : path_(path) {
    fd_ = socket(AF_UNIX, SOCK_DGRAM | SOCK_CLOEXEC, 0);
    sockaddr_un addr{};
    addr.sun_family = AF_UNIX;
    std::strncpy(addr.sun_path, path.c_str(), sizeof(addr.sun_path) - 1);
    bound_ = fd_ >= 0 && bind(fd_, reinterpret_cast<sockaddr*>(&addr), sizeof addr) == 0;
  }
  ~NotifySocket() {
    if (fd_ >= 0) close(fd_);
  }
  bool bound() const { return bound_; }
  // Every message that arrives within waitMs (one datagram may carry several
  // newline-separated assignments; they are split).
  std::vector<std::string> receive(int waitMs) {
    std::vector<std::string> out;
    pollfd p{fd_, POLLIN, 0};
    if (poll(&p, 1, waitMs) != 1) return out;
    char buf[4096];
    const ssize_t n = recv(fd_, buf, sizeof buf, 0);
    if (n <= 0) return out;
    std::string text(buf, static_cast<std::size_t>(n));
    std::size_t start = 0;
    while (start < text.size()) {
      std::size_t nl = text.find('\n', start);
      if (nl == std::string::npos) nl = text.size();
      if (nl > start) out.push_back(text.substr(start, nl - start));
      start = nl + 1;
    }
    return out;
  }

 private:
  std::filesystem::path path_;
  int fd_ = -1;
  bool bound_ = false;
};

bool startsWith(const std::string& s, const char* prefix) {
  return s.rfind(prefix, 0) == 0;
}

// When each set of a session was written: the later modification time of its
// files (ns, CLOCK_REALTIME), in index order.
std::vector<std::int64_t> setWriteTimesNs(const std::filesystem::path& session, int cameras) {
  std::vector<std::int64_t> out;
  for (const auto& row : test::readIndex(session)) {
    std::int64_t latest = 0;
    for (int c = 0; c < cameras; ++c) {
      const auto file = row.find("file_cam" + std::to_string(c));
      struct stat st {};
      if (file == row.end() || stat((session / file->second).c_str(), &st) != 0) return {};
      latest =
          std::max(latest, std::int64_t{st.st_mtim.tv_sec} * 1'000'000'000 + st.st_mtim.tv_nsec);
    }
    out.push_back(latest);
  }
  return out;
}

TEST(SdNotifyTest, ReadyStatusWatchdogOnlyWhileSetsFlowAndStopping) {
  TempDir dir;
  std::string log;
  const test::Flight rendered = test::renderFlight(dir.path(), log);
  ASSERT_FALSE(rendered.calibration.empty()) << log;

  // 30 frames at 10 FPS, a 6 s hole, then 600 more at 10 FPS (the test ends
  // the run with SIGTERM long before). The watchdog interval is 2 s: a stall
  // is a second without a set written (WATCHDOG_USEC / 2), ten frame periods;
  // the hole is six of them. The hole's stall is told apart by its STATUS=
  // line, which counts the sets written: 30, all those before the hole. (The
  // largest gap between two sets written while they flow, printed below, was
  // 108-128 ms in 15 runs at a load average of 9-11 here, 148-220 ms in 8
  // beside stress-ng --cpu 2 --io 1 --vm 1 at 18-19: the limit is 4.5x that.)
  constexpr int kBefore = 30;
  constexpr int kFrames = 630;
  std::vector<std::int64_t> ts;
  const std::int64_t t0 = 1'767'225'600'000'000'000;
  for (int i = 0; i < kFrames; ++i) {
    ts.push_back(t0 + std::int64_t{i} * 100'000'000 + (i >= kBefore ? 6'000'000'000 : 0));
  }
  const test::Flight flight = test::cycledFlight(rendered, dir.path() / "flight", kFrames, ts);

  const auto notifyPath = dir.path() / "notify.sock";
  NotifySocket notify(notifyPath);
  ASSERT_TRUE(notify.bound());
  test::Daemon d(dir.path(), flight, {"--disparity", "15"},
                 {{"NOTIFY_SOCKET", notifyPath.string()}, {"WATCHDOG_USEC", "2000000"}});
  ASSERT_GT(d.pid(), 0);

  // The hole's stall: no set written for the stall limit after the 30th.
  const std::string holeWritten = "| " + std::to_string(kBefore) + " sets written";
  auto isHoleStall = [&](const std::string& m) {
    return startsWith(m, "STATUS=degraded") &&
           m.find("no frame set written") != std::string::npos &&
           m.find(holeWritten) != std::string::npos;
  };

  // Collect until pings have resumed after the hole for a while, then SIGTERM
  // and collect to the end.
  std::vector<std::string> messages;
  bool sawStall = false;
  int pingsAfterStall = 0;
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(60);
  while (pingsAfterStall < 4 && std::chrono::steady_clock::now() < deadline) {
    for (auto& m : notify.receive(200)) {
      if (isHoleStall(m)) sawStall = true;
      if (sawStall && m == "WATCHDOG=1") ++pingsAfterStall;
      messages.push_back(std::move(m));
    }
    if (waitpid(d.pid(), nullptr, WNOHANG) == d.pid()) break;
  }
  ASSERT_EQ(pingsAfterStall, 4) << "pings did not resume after the hole; stderr:\n"
                                << d.stderrText();
  EXPECT_EQ(d.terminate(), 0) << d.stderrText();
  for (auto batch = notify.receive(500); !batch.empty(); batch = notify.receive(500)) {
    for (auto& m : batch) messages.push_back(std::move(m));
  }

  std::string all;
  for (const auto& m : messages) all += m + "\n";
  SCOPED_TRACE(all);

  // READY=1 once, after a STATUS=, before any WATCHDOG=1.
  const auto ready = std::find(messages.begin(), messages.end(), "READY=1");
  ASSERT_NE(ready, messages.end());
  EXPECT_EQ(std::count(messages.begin(), messages.end(), "READY=1"), 1);
  EXPECT_TRUE(std::any_of(messages.begin(), ready,
                          [](const std::string& m) { return startsWith(m, "STATUS="); }));
  EXPECT_TRUE(std::none_of(messages.begin(), ready,
                           [](const std::string& m) { return m == "WATCHDOG=1"; }));

  // Pings while the first 30 sets flow.
  const auto stall = std::find_if(messages.begin(), messages.end(), isHoleStall);
  ASSERT_NE(stall, messages.end());
  EXPECT_GE(std::count(ready, stall, "WATCHDOG=1"), 2);

  // None from the stall until the status says the sets flow again.
  const auto recovered = std::find_if(stall, messages.end(), [](const std::string& m) {
    return startsWith(m, "STATUS=") && !startsWith(m, "STATUS=degraded");
  });
  ASSERT_NE(recovered, messages.end());
  EXPECT_TRUE(startsWith(*recovered, "STATUS=running")) << *recovered;
  EXPECT_EQ(std::count(stall, recovered, "WATCHDOG=1"), 0);
  EXPECT_GE(std::count(recovered, messages.end(), "WATCHDOG=1"), 4);

  // SIGTERM: STOPPING=1, and nothing claims readiness after it.
  const auto stopping = std::find(messages.begin(), messages.end(), "STOPPING=1");
  ASSERT_NE(stopping, messages.end());
  EXPECT_GT(stopping, recovered);
  EXPECT_EQ(std::count(stopping, messages.end(), "READY=1"), 0);
  EXPECT_NE(d.stderrText().find("SIGTERM"), std::string::npos);

  // The margin: the largest gap between two sets written while they flowed
  // (the hole's excluded), against the stall limit.
  std::filesystem::path session;
  for (const auto& e : std::filesystem::directory_iterator(d.outRoot())) {
    if (e.is_directory()) session = e.path();
  }
  const std::vector<std::int64_t> written = setWriteTimesNs(session, 2);
  ASSERT_GT(written.size(), static_cast<std::size_t>(kBefore));
  std::int64_t flowingGap = 0;
  for (std::size_t i = 1; i < written.size(); ++i) {
    if (i != kBefore) flowingGap = std::max(flowingGap, written[i] - written[i - 1]);
  }
  std::printf("sets written: %zu; largest gap while they flowed %.0f ms, hole %.0f ms\n",
              written.size(), static_cast<double>(flowingGap) * 1e-6,
              static_cast<double>(written[kBefore] - written[kBefore - 1]) * 1e-6);
}

}  // namespace
}  // namespace alignd
