#include "daemon/health/systemd_notifier.h"

#include <poll.h>
#include <stdlib.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <unistd.h>

#include <cstring>
#include <filesystem>
#include <optional>
#include <string>

#include <gtest/gtest.h>

namespace alignd {
namespace {

// A real AF_UNIX datagram socket standing in for systemd's notify socket.
class SystemdNotifierTest : public ::testing::Test {
 protected:
  void SetUp() override {
    char dirTemplate[] = "/tmp/alignd-notify-XXXXXX";
    ASSERT_NE(mkdtemp(dirTemplate), nullptr);
    dir_ = dirTemplate;
    path_ = dir_ / "notify.sock";
    fd_ = socket(AF_UNIX, SOCK_DGRAM | SOCK_CLOEXEC, 0);
    ASSERT_GE(fd_, 0);
    sockaddr_un addr{};
    addr.sun_family = AF_UNIX;
    std::strncpy(addr.sun_path, path_.c_str(), sizeof(addr.sun_path) - 1);
    ASSERT_EQ(bind(fd_, reinterpret_cast<sockaddr*>(&addr), sizeof addr), 0) << strerror(errno);
    ASSERT_EQ(setenv("NOTIFY_SOCKET", path_.c_str(), 1), 0);
  }
  void TearDown() override {
    unsetenv("NOTIFY_SOCKET");
    unsetenv("WATCHDOG_USEC");
    unsetenv("WATCHDOG_PID");
    if (fd_ >= 0) close(fd_);
    std::error_code ec;
    std::filesystem::remove_all(dir_, ec);
  }

  // The next datagram, or nullopt when none arrives within `waitMs` (a bound on
  // waiting, not a speed requirement).
  std::optional<std::string> receive(int waitMs = 5000) {
    pollfd p{fd_, POLLIN, 0};
    if (poll(&p, 1, waitMs) != 1) return std::nullopt;
    char buf[4096];
    const ssize_t n = recv(fd_, buf, sizeof buf, 0);
    if (n < 0) return std::nullopt;
    return std::string(buf, static_cast<std::size_t>(n));
  }

  std::filesystem::path dir_;
  std::filesystem::path path_;
  int fd_ = -1;
};

TEST_F(SystemdNotifierTest, SendsReadyStatusWatchdogStopping) {
  SystemdNotifier notifier;
  EXPECT_TRUE(SystemdNotifier::enabled());
  ASSERT_TRUE(notifier.ready().isOk());
  EXPECT_EQ(receive(), "READY=1");
  ASSERT_TRUE(notifier.status("running, 2 cameras, 5.0 Hz").isOk());
  EXPECT_EQ(receive(), "STATUS=running, 2 cameras, 5.0 Hz");
  ASSERT_TRUE(notifier.watchdog().isOk());
  EXPECT_EQ(receive(), "WATCHDOG=1");
  ASSERT_TRUE(notifier.stopping().isOk());
  EXPECT_EQ(receive(), "STOPPING=1");
}

TEST_F(SystemdNotifierTest, ANewlineInTheStatusCannotInjectAnotherAssignment) {
  SystemdNotifier notifier;
  ASSERT_TRUE(notifier.status("degraded\nREADY=1\r\nWATCHDOG=trigger").isOk());
  const auto got = receive();
  ASSERT_TRUE(got.has_value());
  EXPECT_EQ(*got, "STATUS=degraded READY=1  WATCHDOG=trigger");
  EXPECT_EQ(got->find('\n'), std::string::npos);
}

TEST_F(SystemdNotifierTest, NoOpWithoutNotifySocket) {
  unsetenv("NOTIFY_SOCKET");
  SystemdNotifier notifier;
  EXPECT_FALSE(SystemdNotifier::enabled());
  EXPECT_TRUE(notifier.ready().isOk());
  EXPECT_TRUE(notifier.watchdog().isOk());
  EXPECT_TRUE(notifier.stopping().isOk());
  EXPECT_EQ(receive(200), std::nullopt);  // nothing was sent anywhere
}

TEST_F(SystemdNotifierTest, AnUnreachableNotifySocketIsAnErrorNamingIt) {
  const std::string missing = (dir_ / "missing.sock").string();
  ASSERT_EQ(setenv("NOTIFY_SOCKET", missing.c_str(), 1), 0);
  SystemdNotifier notifier;
  const Status s = notifier.ready();
  ASSERT_FALSE(s.isOk());
  EXPECT_NE(s.message().find(missing), std::string::npos) << s.message();
  EXPECT_NE(s.message().find("READY"), std::string::npos) << s.message();
}

TEST_F(SystemdNotifierTest, WatchdogIntervalComesFromWatchdogUsecForThisProcessOnly) {
  EXPECT_EQ(SystemdNotifier::watchdogInterval(), std::nullopt);
  ASSERT_EQ(setenv("WATCHDOG_USEC", "10000000", 1), 0);
  EXPECT_EQ(SystemdNotifier::watchdogInterval(), std::chrono::microseconds(10'000'000));
  ASSERT_EQ(setenv("WATCHDOG_PID", std::to_string(getpid()).c_str(), 1), 0);
  EXPECT_EQ(SystemdNotifier::watchdogInterval(), std::chrono::microseconds(10'000'000));
  // Meant for another process (a parent's watchdog leaking into the environment).
  ASSERT_EQ(setenv("WATCHDOG_PID", std::to_string(getpid() + 1).c_str(), 1), 0);
  EXPECT_EQ(SystemdNotifier::watchdogInterval(), std::nullopt);
}

}  // namespace
}  // namespace alignd
