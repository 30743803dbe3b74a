#include "tools/alignctl/control_client.h"

#include <poll.h>
#include <sys/socket.h>
#include <sys/time.h>
#include <sys/un.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <system_error>

namespace alignd::ctl {

namespace {

constexpr std::size_t kMaxReplyBytes = 16 * 1024 * 1024;

using Clock = std::chrono::steady_clock;

std::string errnoName(int err) {
  switch (err) {
    case ENOENT:
      return "ENOENT";
    case ECONNREFUSED:
      return "ECONNREFUSED";
    case EACCES:
      return "EACCES";
    case EPERM:
      return "EPERM";
    case ENOTDIR:
      return "ENOTDIR";
    case ENOTSOCK:
      return "ENOTSOCK";
    case EAGAIN:
      return "EAGAIN";
    case ETIMEDOUT:
      return "ETIMEDOUT";
    case ECONNRESET:
      return "ECONNRESET";
    case EPIPE:
      return "EPIPE";
    default:
      return "errno " + std::to_string(err);
  }
}

std::string connectHint(int err) {
  switch (err) {
    case ENOENT:
      return "no such socket: is alignd running?";
    case ECONNREFUSED:
      return "nobody listens on it: alignd is not running (stale socket)";
    case EACCES:
    case EPERM:
      return "permission denied: run as root or as a member of the alignd group";
    case EAGAIN:
      return "timed out: alignd is not accepting connections";
    default:
      return std::error_code(err, std::system_category()).message();
  }
}

class SocketFd {
 public:
  explicit SocketFd(int fd) : fd_(fd) {}
  ~SocketFd() {
    if (fd_ >= 0) ::close(fd_);
  }
  SocketFd(const SocketFd&) = delete;
  SocketFd& operator=(const SocketFd&) = delete;
  int get() const { return fd_; }

 private:
  int fd_;
};

int msLeft(Clock::time_point deadline) {
  const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(deadline - Clock::now());
  return left.count() > 0 ? static_cast<int>(left.count()) : 0;
}

}  // namespace

Exchange requestOnce(const std::filesystem::path& socketPath, std::string_view request,
                     std::chrono::milliseconds timeout) {
  Exchange ex;
  const std::string& path = socketPath.native();
  const auto deadline = Clock::now() + timeout;
  auto fail = [&](ExitCode code, std::string why) {
    ex.code = code;
    ex.error = "alignd socket " + path + ": " + why;
    return ex;
  };

  sockaddr_un addr{};
  addr.sun_family = AF_UNIX;
  if (path.empty() || path.size() >= sizeof(addr.sun_path)) {
    return fail(ExitCode::kUnreachable,
                "path must be 1.." + std::to_string(sizeof(addr.sun_path) - 1) + " bytes long");
  }
  std::memcpy(addr.sun_path, path.c_str(), path.size() + 1);

  SocketFd fd(socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0));
  if (fd.get() < 0) return fail(ExitCode::kUnreachable, "socket: " + connectHint(errno));
  // A Unix-socket connect() waits only while the listen backlog is full, for at
  // most SO_SNDTIMEO: that bounds it.
  const auto ms = timeout.count();
  timeval tv{static_cast<time_t>(ms / 1000), static_cast<suseconds_t>((ms % 1000) * 1000)};
  setsockopt(fd.get(), SOL_SOCKET, SO_SNDTIMEO, &tv, sizeof tv);
  if (connect(fd.get(), reinterpret_cast<const sockaddr*>(&addr), sizeof addr) != 0) {
    const int err = errno;
    return fail(ExitCode::kUnreachable,
                "cannot connect (" + errnoName(err) + "): " + connectHint(err));
  }

  std::string line(request);
  line.push_back('\n');
  std::size_t sent = 0;
  while (sent < line.size()) {
    pollfd p{fd.get(), POLLOUT, 0};
    const int rc = poll(&p, 1, msLeft(deadline));
    if (rc < 0 && errno == EINTR) continue;
    if (rc <= 0) return fail(ExitCode::kProtocol, "timed out sending the request");
    const ssize_t n =
        send(fd.get(), line.data() + sent, line.size() - sent, MSG_NOSIGNAL | MSG_DONTWAIT);
    if (n < 0) {
      if (errno == EAGAIN || errno == EINTR) continue;
      const int err = errno;
      // The daemon may have answered (too many clients) and closed: read it.
      if (err == EPIPE || err == ECONNRESET) break;
      return fail(ExitCode::kProtocol, "send (" + errnoName(err) + ")");
    }
    sent += static_cast<std::size_t>(n);
  }

  std::string in;
  char buf[8192];
  while (true) {
    const std::size_t nl = in.find('\n');
    if (nl != std::string::npos) {
      ex.reply = in.substr(0, nl);
      return ex;
    }
    if (in.size() > kMaxReplyBytes) return fail(ExitCode::kProtocol, "reply line too long");
    pollfd p{fd.get(), POLLIN, 0};
    const int rc = poll(&p, 1, msLeft(deadline));
    if (rc < 0 && errno == EINTR) continue;
    if (rc <= 0) {
      return fail(ExitCode::kProtocol,
                  "no reply within " + std::to_string(timeout.count()) + " ms (daemon hung?)");
    }
    const ssize_t n = recv(fd.get(), buf, sizeof buf, MSG_DONTWAIT);
    if (n > 0) {
      in.append(buf, static_cast<std::size_t>(n));
    } else if (n == 0) {
      return fail(ExitCode::kProtocol, "connection closed before a reply line");
    } else if (errno != EAGAIN && errno != EINTR) {
      return fail(ExitCode::kProtocol, "receive (" + errnoName(errno) + ")");
    }
  }
}

}  // namespace alignd::ctl
