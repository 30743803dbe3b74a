#pragma once

// Test-side helpers: a temporary directory, a plain blocking-with-deadline
// Unix-socket client, and the provider that stands in for the pipeline.

#include <poll.h>
#include <stdlib.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstring>
#include <filesystem>
#include <mutex>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <nlohmann/json.hpp>

#include "daemon/health/health_provider.h"

namespace alignd::test {

// Generous bound on any one wait: a liveness limit, not a speed requirement.
constexpr int kWaitMs = 10'000;

// (Not tests/support's TempDir: the health server test links none of
// alignd::test_support, and one name for two classes in one binary would be
// an ODR violation in the daemon test, which links both.)
class SocketTempDir {
 public:
  SocketTempDir() {
    char tmpl[] = "/tmp/alignd-health-XXXXXX";
    if (mkdtemp(tmpl) != nullptr) path_ = tmpl;
  }
  ~SocketTempDir() {
    std::error_code ec;
    std::filesystem::remove_all(path_, ec);
  }
  const std::filesystem::path& path() const { return path_; }

 private:
  std::filesystem::path path_;
};

// One connection to a Unix stream socket.
class LineClient {
 public:
  LineClient() = default;
  LineClient(const LineClient&) = delete;
  LineClient& operator=(const LineClient&) = delete;
  LineClient(LineClient&& o) noexcept : fd_(o.fd_), in_(std::move(o.in_)) { o.fd_ = -1; }
  ~LineClient() { close(); }

  // 0 on success, else errno.
  int connect(const std::filesystem::path& path) {
    fd_ = socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC | SOCK_NONBLOCK, 0);
    if (fd_ < 0) return errno;
    sockaddr_un addr{};
    addr.sun_family = AF_UNIX;
    std::strncpy(addr.sun_path, path.c_str(), sizeof(addr.sun_path) - 1);
    if (::connect(fd_, reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0) return errno;
    return 0;
  }
  void close() {
    if (fd_ >= 0) ::close(fd_);
    fd_ = -1;
  }
  int fd() const { return fd_; }

  // Sends everything (waiting for room up to kWaitMs); false on error (EPIPE...).
  bool sendAll(std::string_view bytes) {
    while (!bytes.empty()) {
      const ssize_t n = ::send(fd_, bytes.data(), bytes.size(), MSG_NOSIGNAL);
      if (n > 0) {
        bytes.remove_prefix(static_cast<std::size_t>(n));
        continue;
      }
      if (n < 0 && errno == EINTR) continue;
      if (n < 0 && errno == EAGAIN) {
        pollfd p{fd_, POLLOUT, 0};
        if (poll(&p, 1, kWaitMs) != 1) return false;
        continue;
      }
      lastErrno_ = errno;
      return false;
    }
    return true;
  }
  bool request(std::string_view line) { return sendAll(std::string(line) + "\n"); }

  // The next line (without '\n'), or nullopt on EOF / error / kWaitMs passing.
  std::optional<std::string> readLine(int waitMs = kWaitMs) {
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::milliseconds(waitMs);
    while (true) {
      const std::size_t nl = in_.find('\n');
      if (nl != std::string::npos) {
        std::string line = in_.substr(0, nl);
        in_.erase(0, nl + 1);
        return line;
      }
      const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(
          deadline - std::chrono::steady_clock::now());
      if (left.count() <= 0) return std::nullopt;
      pollfd p{fd_, POLLIN, 0};
      const int rc = poll(&p, 1, static_cast<int>(left.count()));
      if (rc < 0 && errno == EINTR) continue;
      if (rc <= 0) return std::nullopt;
      char buf[65536];
      const ssize_t n = ::recv(fd_, buf, sizeof buf, 0);
      if (n > 0) {
        in_.append(buf, static_cast<std::size_t>(n));
      } else if (n == 0) {
        eof_ = true;
        return std::nullopt;
      } else if (errno != EAGAIN && errno != EINTR) {
        lastErrno_ = errno;
        return std::nullopt;
      }
    }
  }
  std::optional<nlohmann::json> readJson(int waitMs = kWaitMs) {
    auto line = readLine(waitMs);
    if (!line) return std::nullopt;
    auto doc = nlohmann::json::parse(*line, nullptr, false);
    if (doc.is_discarded()) return std::nullopt;
    return doc;
  }
  // True once the server has closed: EOF or reset, within waitMs.
  bool closedByPeer(int waitMs = kWaitMs) {
    while (readLine(waitMs)) {
    }
    return eof_ || lastErrno_ == ECONNRESET || lastErrno_ == EPIPE;
  }
  int lastErrno() const { return lastErrno_; }

 private:
  int fd_ = -1;
  std::string in_;
  bool eof_ = false;
  int lastErrno_ = 0;
};

// The pipeline is replaced at this boundary by this object: it answers a fixed
// status document and records every control request it receives. (The
// end-to-end test with the daemon and a replay source is a separate test.)
class RecordingProvider : public HealthProvider {
 public:
  nlohmann::json status() override {
    std::lock_guard lock(mutex_);
    ++statusCalls_;
    return document_;
  }
  ControlReply control(const std::vector<std::string>& words) override {
    std::lock_guard lock(mutex_);
    controls_.push_back(words);
    if (words[0] == "set" && words[1] == "altitude") {
      const double m = std::stod(words[2]);
      if (m < 10.0) return ControlReply::failure("altitude " + words[2] + " m is below 10 m");
      return ControlReply::success("altitude set", {{"altitude_m", m}, {"ok", false}});
    }
    return ControlReply::success(words[0] + " " + words[1] + " done");
  }

  void setDocument(nlohmann::json doc) {
    std::lock_guard lock(mutex_);
    document_ = std::move(doc);
  }
  int statusCalls() {
    std::lock_guard lock(mutex_);
    return statusCalls_;
  }
  std::vector<std::vector<std::string>> controls() {
    std::lock_guard lock(mutex_);
    return controls_;
  }

  static nlohmann::json exampleDocument() {
    return nlohmann::json::parse(R"({"state":"running","reasons":[],"uptime_s":12.3,
      "cameras":[{"index":0,"source":"replay:/x","connected":true,"frames":60,"rate_hz":5.0,
        "dropped":{"no_buffer":0,"queue_full":0,"unmatched":0,"incomplete":0},
        "last_frame_age_s":0.1}],
      "pairs":{"made":58,"unmatched":2},
      "queues":[{"name":"cam0->pairing","depth":0,"capacity":8,"dropped":0,"high_water":2}],
      "align_ms":{"p50":9.1,"p99":12.0},"latency_ms":{"p50":30,"p99":45},
      "disparity":{"px":14.15,"source":"altitude","altitude_m":100.0},
      "storage":{"session":"/var/lib/alignd/20261213T042200Z-1","sets_written":58,
        "bytes_written":123,"free_bytes":456,"write_errors":0}})");
  }

 private:
  std::mutex mutex_;
  nlohmann::json document_ = exampleDocument();
  int statusCalls_ = 0;
  std::vector<std::vector<std::string>> controls_;
};

}  // namespace alignd::test
