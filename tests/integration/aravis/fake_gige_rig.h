// Test support: real `arv-fake-gv-camera-0.8` processes (GigE Vision over UDP,
// the real protocol) on 127.0.0.1 and 127.0.0.2, each in the test's own
// network namespace.
//
// Why a namespace: the fake camera binds the GVCP port 3956 of an address that
// an interface must hold. 127.0.0.2 is not on the host's lo, and two test runs
// at once (ctest -j, two people on one machine) would fight over
// 127.0.0.1:3956. So the test process unshares its network namespace (as root,
// or through a user namespace), brings its own lo up and gives it 127.0.0.2 as
// well; the fake cameras and alignd, started from the test, inherit it. Where
// that is not allowed and the host has no 127.0.0.2, the tests skip and say
// why.
#pragma once

#include <arpa/inet.h>
#include <fcntl.h>
#include <net/if.h>
#include <netinet/in.h>
#include <sched.h>
#include <signal.h>
#include <spawn.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>

#include "daemon/storage/session_writer.h"
#include "tests/support/process.h"

extern char** environ;

namespace alignd::test {

inline constexpr const char* kFakeCameraBinary = "arv-fake-gv-camera-0.8";
inline constexpr const char* kAddress0 = "127.0.0.1";
inline constexpr const char* kAddress1 = "127.0.0.2";

// The fake camera's sensor (arvfakecamera.c): 512x512 Mono8 unless changed.
inline constexpr int kFakeWidth = 512;
inline constexpr int kFakeHeight = 512;

inline std::string findOnPath(const std::string& name) {
  const char* path = std::getenv("PATH");
  std::stringstream ss(path != nullptr ? path : "/usr/bin:/bin");
  std::string dir;
  while (std::getline(ss, dir, ':')) {
    const std::filesystem::path candidate = std::filesystem::path(dir) / name;
    if (access(candidate.c_str(), X_OK) == 0) return candidate.string();
  }
  return {};
}

inline bool writeFile(const char* path, const std::string& text) {
  const int fd = ::open(path, O_WRONLY);
  if (fd < 0) return false;
  const bool ok = ::write(fd, text.data(), text.size()) == static_cast<ssize_t>(text.size());
  ::close(fd);
  return ok;
}

// Whether an interface of this namespace holds `address` (UDP bind test).
inline bool addressIsLocal(const char* address) {
  const int fd = socket(AF_INET, SOCK_DGRAM, 0);
  if (fd < 0) return false;
  sockaddr_in sin{};
  sin.sin_family = AF_INET;
  inet_pton(AF_INET, address, &sin.sin_addr);
  const bool ok = bind(fd, reinterpret_cast<sockaddr*>(&sin), sizeof sin) == 0;
  ::close(fd);
  return ok;
}

// Enters a private network namespace with lo up holding 127.0.0.1 and
// 127.0.0.2. Must run while the process has one thread. Returns "" or the
// reason it could not.
inline std::string enterPrivateNetwork() {
  if (unshare(CLONE_NEWNET) != 0) {
    const uid_t uid = getuid();
    const gid_t gid = getgid();
    if (unshare(CLONE_NEWUSER | CLONE_NEWNET) != 0) {
      return std::string("cannot create a network namespace: ") + std::strerror(errno);
    }
    writeFile("/proc/self/setgroups", "deny");
    if (!writeFile("/proc/self/uid_map", "0 " + std::to_string(uid) + " 1") ||
        !writeFile("/proc/self/gid_map", "0 " + std::to_string(gid) + " 1")) {
      return "cannot map the user into the new user namespace";
    }
  }
  const int fd = socket(AF_INET, SOCK_DGRAM, 0);
  if (fd < 0) return std::string("socket: ") + std::strerror(errno);
  ifreq up{};
  std::snprintf(up.ifr_name, IFNAMSIZ, "lo");
  if (ioctl(fd, SIOCGIFFLAGS, &up) != 0)
    return std::string("SIOCGIFFLAGS lo: ") + std::strerror(errno);
  up.ifr_flags = static_cast<short>(up.ifr_flags | IFF_UP | IFF_RUNNING);
  if (ioctl(fd, SIOCSIFFLAGS, &up) != 0)
    return std::string("bringing lo up: ") + std::strerror(errno);
  ifreq alias{};
  std::snprintf(alias.ifr_name, IFNAMSIZ, "lo:1");
  auto* sin = reinterpret_cast<sockaddr_in*>(&alias.ifr_addr);
  sin->sin_family = AF_INET;
  inet_pton(AF_INET, kAddress1, &sin->sin_addr);
  if (ioctl(fd, SIOCSIFADDR, &alias) != 0) {
    ::close(fd);
    return std::string("adding 127.0.0.2 to lo: ") + std::strerror(errno);
  }
  inet_pton(AF_INET, "255.0.0.0", &sin->sin_addr);
  ioctl(fd, SIOCSIFNETMASK, &alias);
  ::close(fd);
  if (!addressIsLocal(kAddress0) || !addressIsLocal(kAddress1)) {
    return "lo does not hold 127.0.0.1 and 127.0.0.2 after setup";
  }
  return {};
}

// Set once by FakeGigeEnvironment: why the fake cameras cannot run ("" = they can).
inline std::string& skipReason() {
  static std::string reason;
  return reason;
}

class FakeGigeEnvironment : public ::testing::Environment {
 public:
  void SetUp() override {
    if (findOnPath(kFakeCameraBinary).empty()) {
      skipReason() = std::string(kFakeCameraBinary) + " not found (Debian package aravis-tools)";
      return;
    }
    const std::string why = enterPrivateNetwork();
    if (!why.empty()) {
      if (!addressIsLocal(kAddress1)) {
        skipReason() = why + ", and the host has no 127.0.0.2";
      } else {
        std::fprintf(stderr, "note: %s; using the host's network\n", why.c_str());
      }
    }
  }
};

// Whether a UDP socket is bound to address:port (/proc/net/udp of this namespace).
inline bool udpPortBound(const char* address, int port) {
  in_addr a{};
  inet_pton(AF_INET, address, &a);
  char key[32];
  std::snprintf(key, sizeof key, "%08X:%04X", a.s_addr, port);
  std::ifstream in("/proc/net/udp");
  std::string line;
  while (std::getline(in, line)) {
    if (line.find(key) != std::string::npos) return true;
  }
  return false;
}

// One arv-fake-gv-camera-0.8 process. The destructor kills it.
class FakeCamera {
 public:
  FakeCamera(std::string address, std::string serial, int lostPerThousand = 0)
      : address_(std::move(address)), serial_(std::move(serial)), lost_(lostPerThousand) {}
  ~FakeCamera() { kill(SIGTERM); }
  // Extra NAME=value entries for the process's environment (set before start()).
  void addEnvironment(std::string entry) { extraEnv_.push_back(std::move(entry)); }
  FakeCamera(const FakeCamera&) = delete;
  FakeCamera& operator=(const FakeCamera&) = delete;

  // Starts the process and waits until it listens on GVCP (bounded).
  ::testing::AssertionResult start() {
    const std::string binary = findOnPath(kFakeCameraBinary);
    std::vector<std::string> args = {binary, "-i", address_, "-s", serial_};
    if (lost_ > 0) {
      args.push_back("-r");
      args.push_back(std::to_string(lost_));
    }
    std::vector<char*> argv;
    for (auto& a : args) argv.push_back(a.data());
    argv.push_back(nullptr);
    std::vector<char*> envp;
    for (char** e = environ; *e != nullptr; ++e) envp.push_back(*e);
    for (auto& e : extraEnv_) envp.push_back(e.data());
    envp.push_back(nullptr);
    posix_spawn_file_actions_t actions;
    posix_spawn_file_actions_init(&actions);
    posix_spawn_file_actions_addopen(&actions, 1, "/dev/null", O_WRONLY, 0);
    const int rc = posix_spawn(&pid_, binary.c_str(), &actions, nullptr, argv.data(), envp.data());
    posix_spawn_file_actions_destroy(&actions);
    if (rc != 0) return ::testing::AssertionFailure() << "spawning " << binary << ": " << rc;
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(10);
    while (std::chrono::steady_clock::now() < deadline) {
      if (udpPortBound(address_.c_str(), 3956)) return ::testing::AssertionSuccess();
      int status = 0;
      if (waitpid(pid_, &status, WNOHANG) == pid_) {
        pid_ = -1;
        return ::testing::AssertionFailure() << binary << " -i " << address_ << " exited at start";
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    return ::testing::AssertionFailure() << binary << " -i " << address_ << " does not listen";
  }

  // SIGKILL: the camera vanishes as if unplugged.
  void kill(int signal = SIGKILL) {
    if (pid_ <= 0) return;
    ::kill(pid_, signal);
    int status = 0;
    waitpid(pid_, &status, 0);
    pid_ = -1;
  }

  // Sends a signal and leaves the process be (SIGSTOP: the camera stops
  // answering without closing anything; SIGCONT: it carries on).
  void signal(int sig) const {
    if (pid_ > 0) ::kill(pid_, sig);
  }

  const std::string& address() const { return address_; }
  const std::string& serial() const { return serial_; }

 private:
  std::string address_;
  std::string serial_;
  int lost_;
  std::vector<std::string> extraEnv_;
  pid_t pid_ = -1;
};

// Polls pred() until it holds or `limit` passes; returns its last value.
template <typename Pred>
bool eventually(Pred pred, std::chrono::seconds limit) {
  const auto deadline = std::chrono::steady_clock::now() + limit;
  while (std::chrono::steady_clock::now() < deadline) {
    if (pred()) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  return pred();
}

// What the end-to-end tests read of one alignd run: the session it made under
// <dir>/out, its index, its end-of-run summary. Derived fixtures start
// `alignd_` with `--out <dir>/out`.
class AligndRunFixture : public ::testing::Test {
 protected:
  explicit AligndRunFixture(const char* tempPrefix) : dir_(tempPrefix) {}

  // The session directory alignd made under --out ("" until it exists).
  std::filesystem::path session() const {
    for (const auto& entry : std::filesystem::directory_iterator(dir_ / "out")) {
      if (entry.is_directory()) return entry.path();
    }
    return {};
  }
  std::size_t rows() const {
    const std::filesystem::path s = session();
    if (s.empty() || !std::filesystem::exists(s / "index.csv")) return 0;
    auto r = readIndex(s / "index.csv");
    return r ? r->size() : 0;
  }
  // "camera C: N frames, M unmatched, ..." of the summary; ~0 when absent.
  // (Parsed with sscanf: GCC 12's -Wmaybe-uninitialized misfires on <regex>
  // in the sanitizer builds.)
  std::uint64_t summaryCount(int camera, const std::string& what) const {
    const std::string out = alignd_.out();
    const std::string key = "camera " + std::to_string(camera) + ": ";
    for (std::size_t pos = out.find(key); pos != std::string::npos; pos = out.find(key, pos + 1)) {
      unsigned long long frames = 0;
      unsigned long long unmatched = 0;
      if (std::sscanf(out.c_str() + pos + key.size(), "%llu frames, %llu unmatched", &frames,
                      &unmatched) == 2) {
        return what == "frames" ? frames : unmatched;
      }
    }
    return ~0ull;
  }
  // Stops alignd with SIGINT; its exit code.
  int interrupt() {
    alignd_.signal(SIGINT);
    return alignd_.wait(std::chrono::seconds(60));
  }
  // Every row complete, in sequence, both files there, and both frames of one
  // firing: host receive times apart by the fake camera's 40 ms trigger poll
  // plus scheduling. A pairing off by one firing would put them a period
  // apart in every row: the median gap is under half a period, and no row's
  // reaches a whole one. Measured at 5 Hz (the gaps printed below, 50 sets a
  // run): median 0.6-7.4 ms, largest 40-116 ms in 10 runs at a load average
  // of 11-14; median 7.3-16.6 ms, largest 47-93 ms in 8 runs beside stress-ng
  // --cpu 2 --io 1 --vm 1 (load 17-18); camera 1 paired one firing late
  // (broken on purpose): median 200.5 ms, largest 297 ms. So the row bound
  // leaves 84 ms above the largest gap seen, the median's 83 ms.
  void checkIndex(std::int64_t periodNs) {
    auto rowsRead = readIndex(session() / "index.csv");
    ASSERT_TRUE(rowsRead) << rowsRead.message();
    std::uint64_t seq = rowsRead->empty() ? 0 : rowsRead->front().seq;
    std::vector<std::int64_t> gaps;
    for (const IndexRow& row : rowsRead.value()) {
      EXPECT_EQ(row.seq, seq++);
      ASSERT_EQ(row.timestampsNs.size(), 2u);
      const std::int64_t gap = std::abs(row.timestampsNs[0] - row.timestampsNs[1]);
      gaps.push_back(gap);
      EXPECT_LT(gap, periodNs) << "set " << row.seq;
      ASSERT_EQ(row.files.size(), 2u);
      for (const std::string& f : row.files) {
        EXPECT_GT(std::filesystem::file_size(session() / f),
                  static_cast<std::uintmax_t>(kFakeWidth) * kFakeHeight)
            << f;
      }
    }
    if (!gaps.empty()) {
      std::nth_element(gaps.begin(), gaps.begin() + gaps.size() / 2, gaps.end());
      EXPECT_LT(gaps[gaps.size() / 2], periodNs / 2) << "median gap between the cameras";
      std::printf("index: %zu sets; gap between the cameras: median %.1f ms, largest %.1f ms\n",
                  gaps.size(), static_cast<double>(gaps[gaps.size() / 2]) * 1e-6,
                  static_cast<double>(*std::max_element(gaps.begin(), gaps.end())) * 1e-6);
    }
  }

  TempDir dir_;
  Process alignd_;
};

}  // namespace alignd::test
