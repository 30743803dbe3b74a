#include "drivers/mavlink/mavlink_transport.h"

#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <poll.h>
#include <pthread.h>
#include <sys/eventfd.h>
#include <sys/socket.h>
#include <termios.h>
#include <unistd.h>

#include <array>
#include <cerrno>
#include <charconv>
#include <cstring>
#include <ctime>
#include <stdexcept>

namespace alignd::mavlink {
namespace {

std::int64_t monotonicNs() {
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return std::int64_t{ts.tv_sec} * 1'000'000'000 + ts.tv_nsec;
}

int parseInt(std::string_view text, std::string_view what, std::string_view endpoint) {
  int value = 0;
  const auto [end, ec] = std::from_chars(text.data(), text.data() + text.size(), value);
  if (ec != std::errc{} || end != text.data() + text.size() || value < 0) {
    throw std::invalid_argument("telemetry endpoint '" + std::string(endpoint) + "': " +
                                std::string(what) + " '" + std::string(text) + "' is not a number");
  }
  return value;
}

speed_t baudConstant(int baud) {
  switch (baud) {
    case 9600:
      return B9600;
    case 19200:
      return B19200;
    case 38400:
      return B38400;
    case 57600:
      return B57600;
    case 115200:
      return B115200;
    case 230400:
      return B230400;
    case 460800:
      return B460800;
    case 500000:
      return B500000;
    case 921600:
      return B921600;
    case 1000000:
      return B1000000;
    case 1500000:
      return B1500000;
    case 2000000:
      return B2000000;
    case 3000000:
      return B3000000;
    default:
      return 0;
  }
}

std::string errnoText() {
  return std::strerror(errno);
}

}  // namespace

Endpoint parseEndpoint(std::string_view text) {
  Endpoint e;
  const auto first = text.find(':');
  const auto last = text.rfind(':');
  if (first == std::string_view::npos || first == last) {
    throw std::invalid_argument("telemetry endpoint '" + std::string(text) +
                                "': expected udp:HOST:PORT or serial:DEVICE:BAUD");
  }
  const std::string_view scheme = text.substr(0, first);
  const std::string_view middle = text.substr(first + 1, last - first - 1);
  const std::string_view tail = text.substr(last + 1);
  if (scheme == "udp") {
    e.kind = Endpoint::Kind::kUdp;
    e.host = std::string(middle);
    e.port = parseInt(tail, "port", text);
    in_addr addr{};
    if (e.port > 65535 || inet_pton(AF_INET, e.host.c_str(), &addr) != 1) {
      throw std::invalid_argument("telemetry endpoint '" + std::string(text) +
                                  "': expected an IPv4 address and a port up to 65535");
    }
  } else if (scheme == "serial") {
    e.kind = Endpoint::Kind::kSerial;
    e.device = std::string(middle);
    e.baud = parseInt(tail, "baud rate", text);
    if (e.device.empty() || baudConstant(e.baud) == 0) {
      throw std::invalid_argument("telemetry endpoint '" + std::string(text) +
                                  "': unsupported baud rate " + std::string(tail));
    }
  } else {
    throw std::invalid_argument("telemetry endpoint '" + std::string(text) +
                                "': the scheme must be udp or serial, not '" + std::string(scheme) +
                                "'");
  }
  return e;
}

Transport::Transport(Endpoint endpoint, int followSystem)
    : endpoint_(std::move(endpoint)), parser_(followSystem) {}

Transport::~Transport() {
  stop();
}

void Transport::openUdp() {
  fd_ = socket(AF_INET, SOCK_DGRAM | SOCK_CLOEXEC | SOCK_NONBLOCK, 0);
  if (fd_ < 0) throw std::runtime_error("telemetry: socket(): " + errnoText());
  const int one = 1;
  setsockopt(fd_, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one);
  setsockopt(fd_, SOL_SOCKET, SO_RXQ_OVFL, &one, sizeof one);
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_port = htons(static_cast<std::uint16_t>(endpoint_.port));
  inet_pton(AF_INET, endpoint_.host.c_str(), &addr.sin_addr);
  if (bind(fd_, reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0) {
    throw std::runtime_error("telemetry: cannot bind udp:" + endpoint_.host + ":" +
                             std::to_string(endpoint_.port) + ": " + errnoText());
  }
  socklen_t len = sizeof addr;
  getsockname(fd_, reinterpret_cast<sockaddr*>(&addr), &len);
  boundPort_ = ntohs(addr.sin_port);
}

void Transport::openSerial() {
  fd_ = open(endpoint_.device.c_str(), O_RDWR | O_NOCTTY | O_NONBLOCK | O_CLOEXEC);
  if (fd_ < 0) {
    throw std::runtime_error("telemetry: cannot open " + endpoint_.device + ": " + errnoText());
  }
  termios tio{};
  if (tcgetattr(fd_, &tio) != 0) {
    throw std::runtime_error("telemetry: " + endpoint_.device +
                             " is not a terminal: " + errnoText());
  }
  cfmakeraw(&tio);
  tio.c_cflag |= CLOCAL | CREAD;
  tio.c_cflag &= ~static_cast<tcflag_t>(CRTSCTS);
  tio.c_cc[VMIN] = 0;
  tio.c_cc[VTIME] = 0;
  const speed_t speed = baudConstant(endpoint_.baud);
  if (cfsetispeed(&tio, speed) != 0 || cfsetospeed(&tio, speed) != 0 ||
      tcsetattr(fd_, TCSANOW, &tio) != 0) {
    throw std::runtime_error("telemetry: cannot set " + endpoint_.device + " to raw at " +
                             std::to_string(endpoint_.baud) + " baud: " + errnoText());
  }
  tcflush(fd_, TCIFLUSH);
}

void Transport::closeAll() {
  if (fd_ >= 0) close(fd_);
  if (wakeFd_ >= 0) close(wakeFd_);
  fd_ = wakeFd_ = -1;
}

void Transport::start(MessageSink& sink) {
  if (running()) throw std::logic_error("telemetry transport already running");
  try {
    wakeFd_ = eventfd(0, EFD_CLOEXEC | EFD_NONBLOCK);
    if (wakeFd_ < 0) throw std::runtime_error("telemetry: eventfd(): " + errnoText());
    if (endpoint_.kind == Endpoint::Kind::kUdp) {
      openUdp();
    } else {
      openSerial();
    }
    thread_ = std::thread([this, s = &sink] { run(s); });
  } catch (...) {
    closeAll();
    throw;
  }
}

void Transport::stop() {
  if (!running()) return;
  const std::uint64_t one = 1;
  [[maybe_unused]] const auto n = write(wakeFd_, &one, sizeof one);
  thread_.join();
  closeAll();
}

ssize_t Transport::receiveDatagram(std::uint8_t* data, std::size_t size) {
  // SO_RXQ_OVFL: each datagram carries the socket's running count of the
  // datagrams the kernel dropped because the receive buffer was full.
  iovec iov{data, size};
  alignas(cmsghdr) char control[CMSG_SPACE(sizeof(std::uint32_t))];
  msghdr msg{};
  msg.msg_iov = &iov;
  msg.msg_iovlen = 1;
  msg.msg_control = control;
  msg.msg_controllen = sizeof control;
  const ssize_t n = recvmsg(fd_, &msg, 0);
  if (n < 0) return n;
  for (cmsghdr* c = CMSG_FIRSTHDR(&msg); c != nullptr; c = CMSG_NXTHDR(&msg, c)) {
    if (c->cmsg_level == SOL_SOCKET && c->cmsg_type == SO_RXQ_OVFL) {
      std::uint32_t dropped = 0;
      std::memcpy(&dropped, CMSG_DATA(c), sizeof dropped);
      stats_.droppedDatagrams.store(dropped, std::memory_order_relaxed);
    }
  }
  if (msg.msg_flags & MSG_TRUNC) stats_.readErrors.fetch_add(1, std::memory_order_relaxed);
  return n;
}

void Transport::run(MessageSink* sink) {
  pthread_setname_np(pthread_self(), "alignd-mavlink");
  // One UDP datagram is at most 64 KiB; a serial read returns what the driver holds.
  std::array<std::uint8_t, 65536> buffer;
  std::array<pollfd, 2> fds{pollfd{fd_, POLLIN, 0}, pollfd{wakeFd_, POLLIN, 0}};
  for (;;) {
    if (poll(fds.data(), fds.size(), -1) < 0) {
      if (errno == EINTR) continue;
      stats_.readErrors.fetch_add(1, std::memory_order_relaxed);
      return;
    }
    if (fds[1].revents != 0) return;
    if (fds[0].revents & (POLLERR | POLLHUP | POLLNVAL)) {
      // A serial device that went away: count it, and keep waiting for stop().
      stats_.readErrors.fetch_add(1, std::memory_order_relaxed);
      fds[0].fd = -1;
      continue;
    }
    for (;;) {
      const ssize_t n = endpoint_.kind == Endpoint::Kind::kUdp
                            ? receiveDatagram(buffer.data(), buffer.size())
                            : read(fd_, buffer.data(), buffer.size());
      if (n <= 0) {
        if (n < 0 && errno != EAGAIN && errno != EWOULDBLOCK && errno != EINTR) {
          stats_.readErrors.fetch_add(1, std::memory_order_relaxed);
        }
        break;
      }
      const std::int64_t now = monotonicNs();
      stats_.reads.fetch_add(1, std::memory_order_relaxed);
      stats_.lastReceiptNs.store(now, std::memory_order_relaxed);
      parser_.feed({buffer.data(), static_cast<std::size_t>(n)}, now, *sink);
    }
  }
}

}  // namespace alignd::mavlink
