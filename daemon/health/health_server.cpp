#include "daemon/health/health_server.h"

#include <pthread.h>
#include <sys/epoll.h>
#include <sys/eventfd.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstring>
#include <exception>
#include <optional>
#include <string_view>
#include <system_error>
#include <unordered_map>
#include <utility>
#include <vector>

#include <spdlog/spdlog.h>

#include "daemon/core/clock.h"

namespace alignd {

namespace {

constexpr std::size_t kEchoLimit = 80;                   // bytes of a bad request quoted back
constexpr int kReadsPerWakeup = 16;                      // bounded work per client per wakeup
constexpr std::int64_t kClosingGraceNs = 1'000'000'000;  // to flush a last error line
constexpr std::int64_t kRejectLogEveryNs = 10'000'000'000;

std::string errnoText(int err) {
  return std::error_code(err, std::system_category()).message();
}

// Owns one file descriptor.
class Fd {
 public:
  Fd() = default;
  explicit Fd(int fd) : fd_(fd) {}
  Fd(Fd&& other) noexcept : fd_(std::exchange(other.fd_, -1)) {}
  Fd& operator=(Fd&& other) noexcept {
    if (this != &other) {
      reset();
      fd_ = std::exchange(other.fd_, -1);
    }
    return *this;
  }
  Fd(const Fd&) = delete;
  Fd& operator=(const Fd&) = delete;
  ~Fd() { reset(); }
  int get() const { return fd_; }
  bool valid() const { return fd_ >= 0; }
  void reset() {
    if (fd_ >= 0) ::close(fd_);
    fd_ = -1;
  }

 private:
  int fd_ = -1;
};

std::string dumpLine(const nlohmann::json& doc) {
  // replace: a stray invalid UTF-8 byte in a provider string must not throw.
  return doc.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace) + "\n";
}

std::string errorLine(std::string_view error) {
  return dumpLine(nlohmann::json{{"ok", false}, {"error", error}});
}

// Printable ASCII as it is, every other byte as \xNN, at most kEchoLimit bytes
// of input: what is quoted back of a request nobody understood.
std::string sanitize(std::string_view text) {
  static constexpr char kHex[] = "0123456789abcdef";
  std::string out;
  const std::size_t n = std::min(text.size(), kEchoLimit);
  for (std::size_t i = 0; i < n; ++i) {
    const auto c = static_cast<unsigned char>(text[i]);
    if (c >= 0x20 && c < 0x7f) {
      out.push_back(static_cast<char>(c));
    } else {
      out += "\\x";
      out.push_back(kHex[c >> 4]);
      out.push_back(kHex[c & 0xf]);
    }
  }
  if (text.size() > n) out += "...";
  return out;
}

std::vector<std::string> splitWords(std::string_view line) {
  std::vector<std::string> words;
  std::size_t i = 0;
  while (i < line.size()) {
    while (i < line.size() && (line[i] == ' ' || line[i] == '\t')) ++i;
    std::size_t j = i;
    while (j < line.size() && line[j] != ' ' && line[j] != '\t') ++j;
    if (j > i) words.emplace_back(line.substr(i, j - i));
    i = j;
  }
  return words;
}

bool isFiniteNumber(const std::string& text) {
  double value = 0.0;
  const char* end = text.data() + text.size();
  auto [ptr, ec] = std::from_chars(text.data(), end, value);
  return ec == std::errc() && ptr == end && std::isfinite(value);
}

// std::nullopt when `words` is a well-formed control request, else why not.
std::optional<std::string> checkControl(const std::vector<std::string>& words) {
  const std::string& verb = words[0];
  if (verb == "set") {
    if (words.size() == 3 && (words[1] == "disparity" || words[1] == "altitude")) {
      if (isFiniteNumber(words[2])) return std::nullopt;
      return "set " + words[1] + ": '" + sanitize(words[2]) + "' is not a number";
    }
    return std::string("usage: set disparity <px> | set altitude <m>");
  }
  if (verb == "record") {
    if (words.size() == 2 && (words[1] == "pause" || words[1] == "resume")) return std::nullopt;
    return std::string("usage: record pause | record resume");
  }
  if (words.size() == 2 && words[1] == "new") return std::nullopt;
  return std::string("usage: session new");
}

Result<sockaddr_un> unixAddress(const std::filesystem::path& path) {
  sockaddr_un addr{};
  addr.sun_family = AF_UNIX;
  const std::string& s = path.native();
  if (s.empty() || s.size() >= sizeof(addr.sun_path)) {
    return Status::error("health socket '" + s + "': path must be 1.." +
                         std::to_string(sizeof(addr.sun_path) - 1) + " bytes long");
  }
  std::memcpy(addr.sun_path, s.c_str(), s.size() + 1);
  return addr;
}

}  // namespace

RequestLine parseRequestLine(std::string_view line) {
  RequestLine r;
  r.words = splitWords(line);
  if (r.words.empty()) {
    r.error = "empty request";
    return r;
  }
  const std::string& verb = r.words[0];
  if ((verb == "status" || verb == "help") && r.words.size() == 1) return r;
  if (verb == "set" || verb == "record" || verb == "session") {
    if (auto problem = checkControl(r.words)) r.error = *problem;
    return r;
  }
  r.error = "unknown request '" + sanitize(line) + "'";
  return r;
}

nlohmann::json toJson(const HealthCounters& c) {
  return nlohmann::json{{"requests", c.requests},
                        {"errors", c.errors},
                        {"clients", c.clientsNow},
                        {"clients_accepted", c.clientsAccepted},
                        {"clients_rejected", c.clientsRejected},
                        {"clients_dropped", c.clientsDropped},
                        {"clients_timed_out", c.clientsTimedOut}};
}

struct HealthServer::Impl {
  struct Client {
    Fd fd;
    std::string in;   // bytes of the request line being received
    std::string out;  // reply bytes the socket has not taken yet
    std::int64_t lastActivityNs = 0;
    std::int64_t closingSinceNs = 0;
    bool reading = true;   // EPOLLIN wanted
    bool writing = false;  // EPOLLOUT wanted
    bool closing = false;  // close once `out` is flushed
    bool dead = false;     // close at the end of this event
  };

  Impl(const HealthServerOptions& o, HealthProvider& p, HealthServer& s)
      : options(o), provider(p), server(s) {}

  const HealthServerOptions& options;
  HealthProvider& provider;
  HealthServer& server;

  Fd listenFd;
  Fd epollFd;
  Fd wakeFd;
  ino_t socketInode = 0;
  std::thread thread;
  std::atomic<bool> stopRequested{false};
  bool started = false;
  bool listenPaused = false;  // out of descriptors: stop accepting for a tick
  std::int64_t lastRejectLogNs = 0;
  std::unordered_map<int, std::unique_ptr<Client>> clients;

  std::atomic<std::uint64_t> requests{0};
  std::atomic<std::uint64_t> errors{0};
  std::atomic<std::uint64_t> clientsNow{0};
  std::atomic<std::uint64_t> clientsAccepted{0};
  std::atomic<std::uint64_t> clientsRejected{0};
  std::atomic<std::uint64_t> clientsDropped{0};
  std::atomic<std::uint64_t> clientsTimedOut{0};

  Status bindSocket();
  void run();
  void acceptAll();
  void onClientEvent(Client& c, std::uint32_t events);
  void readFrom(Client& c);
  void feed(Client& c);
  void handleLine(Client& c, std::string_view line);
  std::string answer(std::string_view line, bool& isError);
  void queue(Client& c, std::string_view bytes);
  void flush(Client& c);
  void updateInterest(Client& c);
  void closeClient(int fd);
  void sweep(std::int64_t nowNs);
  int tickMs() const;
};

HealthServer::HealthServer(HealthServerOptions options, HealthProvider& provider)
    : options_(std::move(options)),
      provider_(provider),
      impl_(std::make_unique<Impl>(options_, provider_, *this)) {}

HealthServer::~HealthServer() {
  stop();
}

HealthCounters HealthServer::counters() const {
  HealthCounters c;
  c.requests = impl_->requests.load(std::memory_order_relaxed);
  c.errors = impl_->errors.load(std::memory_order_relaxed);
  c.clientsNow = impl_->clientsNow.load(std::memory_order_relaxed);
  c.clientsAccepted = impl_->clientsAccepted.load(std::memory_order_relaxed);
  c.clientsRejected = impl_->clientsRejected.load(std::memory_order_relaxed);
  c.clientsDropped = impl_->clientsDropped.load(std::memory_order_relaxed);
  c.clientsTimedOut = impl_->clientsTimedOut.load(std::memory_order_relaxed);
  return c;
}

Status HealthServer::start() {
  if (impl_->started) return Status::error("health server: start() called twice");
  if (options_.maxClients < 1 || options_.maxRequestBytes < 16 || options_.maxOutputBytes < 1024 ||
      options_.idleTimeout.count() <= 0) {
    return Status::error(
        "health server: options out of range (max_clients >= 1, max_request_bytes >= 16, "
        "max_output_bytes >= 1024, idle_timeout > 0)");
  }
  if (Status s = impl_->bindSocket(); !s) return s;

  impl_->epollFd = Fd(epoll_create1(EPOLL_CLOEXEC));
  impl_->wakeFd = Fd(eventfd(0, EFD_NONBLOCK | EFD_CLOEXEC));
  if (!impl_->epollFd.valid() || !impl_->wakeFd.valid()) {
    const int err = errno;
    stop();
    return Status::error("health server: epoll/eventfd: " + errnoText(err));
  }
  for (int fd : {impl_->listenFd.get(), impl_->wakeFd.get()}) {
    epoll_event ev{};
    ev.events = EPOLLIN;
    ev.data.fd = fd;
    if (epoll_ctl(impl_->epollFd.get(), EPOLL_CTL_ADD, fd, &ev) != 0) {
      const int err = errno;
      stop();
      return Status::error("health server: epoll_ctl: " + errnoText(err));
    }
  }
  impl_->started = true;
  impl_->thread = std::thread([this] { impl_->run(); });
  spdlog::info("health socket listening at {}", options_.socketPath.string());
  return Status::ok();
}

void HealthServer::stop() {
  Impl& d = *impl_;
  if (d.thread.joinable()) {
    d.stopRequested.store(true, std::memory_order_release);
    const std::uint64_t one = 1;
    [[maybe_unused]] ssize_t n = ::write(d.wakeFd.get(), &one, sizeof one);
    d.thread.join();
  }
  d.clients.clear();
  d.clientsNow.store(0, std::memory_order_relaxed);
  if (d.listenFd.valid()) {
    d.listenFd.reset();
    // Remove the file only if it is still ours (not a newer instance's).
    struct stat st {};
    if (lstat(options_.socketPath.c_str(), &st) == 0 && st.st_ino == d.socketInode) {
      ::unlink(options_.socketPath.c_str());
    }
  }
  d.epollFd.reset();
  d.wakeFd.reset();
}

Status HealthServer::Impl::bindSocket() {
  const std::filesystem::path& path = options.socketPath;
  auto addr = unixAddress(path);
  if (!addr) return addr.status();
  const std::string where = "health socket '" + path.string() + "'";

  const std::filesystem::path parent = path.has_parent_path() ? path.parent_path() : ".";
  std::error_code ec;
  if (!std::filesystem::exists(parent, ec)) {
    if (!std::filesystem::create_directories(parent, ec) && ec) {
      return Status::error(where + ": cannot create directory '" + parent.string() +
                           "': " + ec.message());
    }
    std::filesystem::permissions(parent, std::filesystem::perms(0750),
                                 std::filesystem::perm_options::replace, ec);
  }

  // An existing file: take it over only when it is a socket nobody serves.
  struct stat st {};
  if (lstat(path.c_str(), &st) == 0) {
    if (!S_ISSOCK(st.st_mode)) {
      return Status::error(where + ": exists and is not a socket; not removing it");
    }
    Fd probe(socket(AF_UNIX, SOCK_STREAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0));
    if (!probe.valid()) return Status::error(where + ": socket: " + errnoText(errno));
    const int rc =
        connect(probe.get(), reinterpret_cast<const sockaddr*>(&addr.value()), sizeof(sockaddr_un));
    const int err = errno;
    if (rc == 0 || err == EAGAIN) {
      return Status::error(where + ": another process is serving it (is alignd already running?)");
    }
    if (err != ECONNREFUSED) return Status::error(where + ": probing it: " + errnoText(err));
    spdlog::info("removing stale socket {}", path.string());
    if (::unlink(path.c_str()) != 0 && errno != ENOENT) {
      return Status::error(where + ": cannot remove the stale socket: " + errnoText(errno));
    }
  }

  // Bind under a temporary name, set the mode, then rename into place: the
  // socket never appears under its real name with a wider mode.
  const std::filesystem::path temp =
      parent / ("." + path.filename().string() + "." + std::to_string(getpid()) + ".tmp");
  auto tempAddr = unixAddress(temp);
  if (!tempAddr) return tempAddr.status();
  ::unlink(temp.c_str());

  Fd fd(socket(AF_UNIX, SOCK_STREAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0));
  if (!fd.valid()) return Status::error(where + ": socket: " + errnoText(errno));
  if (bind(fd.get(), reinterpret_cast<const sockaddr*>(&tempAddr.value()), sizeof(sockaddr_un)) !=
      0) {
    return Status::error(where + ": bind '" + temp.string() + "': " + errnoText(errno));
  }
  if (chmod(temp.c_str(), 0660) != 0 || listen(fd.get(), 64) != 0 ||
      std::rename(temp.c_str(), path.c_str()) != 0) {
    const int err = errno;
    ::unlink(temp.c_str());
    return Status::error(where + ": chmod/listen/rename: " + errnoText(err));
  }
  if (lstat(path.c_str(), &st) == 0) socketInode = st.st_ino;
  listenFd = std::move(fd);
  return Status::ok();
}

int HealthServer::Impl::tickMs() const {
  const auto idle = options.idleTimeout.count();
  return static_cast<int>(std::clamp<long long>(idle / 4, 10, 250));
}

void HealthServer::Impl::run() {
  pthread_setname_np(pthread_self(), "alignd-health");
  std::array<epoll_event, 64> events{};
  while (!stopRequested.load(std::memory_order_acquire)) {
    const int n =
        epoll_wait(epollFd.get(), events.data(), static_cast<int>(events.size()), tickMs());
    if (n < 0 && errno != EINTR) {
      spdlog::error("health server: epoll_wait: {}", errnoText(errno));
    }
    for (int i = 0; i < n; ++i) {
      const int fd = events[static_cast<std::size_t>(i)].data.fd;
      if (fd == wakeFd.get()) {
        std::uint64_t value = 0;
        [[maybe_unused]] ssize_t r = ::read(fd, &value, sizeof value);
      } else if (fd == listenFd.get()) {
        acceptAll();
      } else if (auto it = clients.find(fd); it != clients.end()) {
        Client& c = *it->second;
        onClientEvent(c, events[static_cast<std::size_t>(i)].events);
        if (c.dead) closeClient(fd);
      }
    }
    sweep(monotonicNs());
  }
}

void HealthServer::Impl::acceptAll() {
  while (true) {
    Fd fd(accept4(listenFd.get(), nullptr, nullptr, SOCK_NONBLOCK | SOCK_CLOEXEC));
    if (!fd.valid()) {
      const int err = errno;
      if (err == EINTR || err == ECONNABORTED) continue;
      if (err == EMFILE || err == ENFILE || err == ENOBUFS || err == ENOMEM) {
        // The listening socket stays readable: without a pause this would spin.
        spdlog::warn("health server: accept: {}; pausing accepts", errnoText(err));
        epoll_ctl(epollFd.get(), EPOLL_CTL_DEL, listenFd.get(), nullptr);
        listenPaused = true;
      } else if (err != EAGAIN) {
        spdlog::warn("health server: accept: {}", errnoText(err));
      }
      return;
    }
    const std::int64_t now = monotonicNs();
    if (clients.size() >= static_cast<std::size_t>(options.maxClients)) {
      // Accept and close rather than leave it in the backlog: the client learns
      // why at once instead of hanging until its own timeout.
      const std::string line =
          errorLine("too many clients (" + std::to_string(options.maxClients) + ")");
      [[maybe_unused]] ssize_t w =
          send(fd.get(), line.data(), line.size(), MSG_NOSIGNAL | MSG_DONTWAIT);
      clientsRejected.fetch_add(1, std::memory_order_relaxed);
      if (now - lastRejectLogNs > kRejectLogEveryNs) {
        lastRejectLogNs = now;
        spdlog::warn("health server: too many clients ({}), turning connections away ({} so far)",
                     options.maxClients, clientsRejected.load(std::memory_order_relaxed));
      }
      continue;  // fd closes here
    }
    auto c = std::make_unique<Client>();
    c->lastActivityNs = now;
    c->in.reserve(options.maxRequestBytes + 1);
    epoll_event ev{};
    ev.events = EPOLLIN;
    ev.data.fd = fd.get();
    if (epoll_ctl(epollFd.get(), EPOLL_CTL_ADD, fd.get(), &ev) != 0) {
      spdlog::warn("health server: epoll_ctl add: {}", errnoText(errno));
      continue;
    }
    const int key = fd.get();
    c->fd = std::move(fd);
    clients.emplace(key, std::move(c));
    clientsNow.store(clients.size(), std::memory_order_relaxed);
    clientsAccepted.fetch_add(1, std::memory_order_relaxed);
  }
}

void HealthServer::Impl::onClientEvent(Client& c, std::uint32_t events) {
  if (c.reading && (events & (EPOLLIN | EPOLLHUP | EPOLLERR))) {
    readFrom(c);
  } else if (events & (EPOLLHUP | EPOLLERR)) {
    c.dead = true;  // gone, and nothing more to read: what is queued cannot arrive
  }
  if (!c.dead && (events & EPOLLOUT)) flush(c);
  if (!c.dead && c.closing && c.out.empty()) c.dead = true;
  if (!c.dead) updateInterest(c);
}

void HealthServer::Impl::readFrom(Client& c) {
  char buf[4096];
  for (int i = 0; i < kReadsPerWakeup && c.reading && !c.dead; ++i) {
    const ssize_t r = recv(c.fd.get(), buf, sizeof buf, 0);
    if (r > 0) {
      c.lastActivityNs = monotonicNs();
      c.in.append(buf, static_cast<std::size_t>(r));
      feed(c);
    } else if (r == 0) {
      // The client has finished sending: answer a last line without '\n'
      // (`printf status | socat ...`), flush, close.
      if (!c.in.empty() && !c.closing) {
        std::string last = std::move(c.in);
        c.in.clear();
        handleLine(c, last);
      }
      c.reading = false;
      if (!c.closing) {
        c.closing = true;
        c.closingSinceNs = monotonicNs();
      }
    } else if (errno == EINTR) {
      continue;
    } else {
      if (errno != EAGAIN) c.dead = true;
      return;
    }
  }
}

void HealthServer::Impl::feed(Client& c) {
  std::size_t start = 0;
  bool tooLong = false;
  while (!c.dead && !c.closing) {
    const std::size_t nl = c.in.find('\n', start);
    if (nl == std::string::npos) break;
    if (nl - start > options.maxRequestBytes) {
      tooLong = true;
      break;
    }
    handleLine(c, std::string_view(c.in.data() + start, nl - start));
    start = nl + 1;
  }
  if (!tooLong) {
    c.in.erase(0, start);
    tooLong = c.in.size() > options.maxRequestBytes;  // a line still growing
  }
  if (tooLong && !c.closing && !c.dead) {
    requests.fetch_add(1, std::memory_order_relaxed);
    errors.fetch_add(1, std::memory_order_relaxed);
    queue(c, errorLine("request too long (limit " + std::to_string(options.maxRequestBytes) +
                       " bytes)"));
    c.reading = false;
    c.closing = true;
    c.closingSinceNs = monotonicNs();
  }
  if (c.closing) {
    c.in.clear();
    c.in.shrink_to_fit();
  }
}

void HealthServer::Impl::handleLine(Client& c, std::string_view line) {
  if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
  bool isError = false;
  const std::string reply = answer(line, isError);
  requests.fetch_add(1, std::memory_order_relaxed);
  if (isError) errors.fetch_add(1, std::memory_order_relaxed);
  queue(c, reply);
}

std::string HealthServer::Impl::answer(std::string_view line, bool& isError) {
  isError = true;
  const RequestLine request = parseRequestLine(line);
  if (!request.error.empty()) return errorLine(request.error);
  const std::vector<std::string>& words = request.words;
  const std::string& verb = words[0];
  if (verb == "status" && words.size() == 1) {
    try {
      nlohmann::json doc = provider.status();
      if (doc.is_object() && !doc.contains("health")) doc["health"] = toJson(server.counters());
      isError = false;
      return dumpLine(doc);
    } catch (const std::exception& e) {
      return errorLine(std::string("status failed: ") + e.what());
    }
  }
  if (verb == "help" && words.size() == 1) {
    isError = false;
    return dumpLine(nlohmann::json{{"ok", true},
                                   {"requests",
                                    {"status", "set disparity <px>", "set altitude <m>",
                                     "record pause", "record resume", "session new", "help"}}});
  }
  if (verb == "set" || verb == "record" || verb == "session") {
    try {
      ControlReply reply = provider.control(words);
      if (!reply.ok) return errorLine(reply.message.empty() ? "refused" : reply.message);
      nlohmann::json doc{{"ok", true}};
      if (!reply.message.empty()) doc["message"] = reply.message;
      if (reply.data.is_object()) {
        for (auto& [key, value] : reply.data.items()) {
          if (key != "ok") doc[key] = value;
        }
      }
      isError = false;
      return dumpLine(doc);
    } catch (const std::exception& e) {
      return errorLine(std::string("control failed: ") + e.what());
    }
  }
  return errorLine("unknown request '" + sanitize(line) + "'");
}

void HealthServer::Impl::queue(Client& c, std::string_view bytes) {
  if (c.out.empty()) {
    // Most replies go straight into the socket; only the rest is buffered.
    while (!bytes.empty()) {
      const ssize_t n = send(c.fd.get(), bytes.data(), bytes.size(), MSG_NOSIGNAL | MSG_DONTWAIT);
      if (n > 0) {
        bytes.remove_prefix(static_cast<std::size_t>(n));
        c.lastActivityNs = monotonicNs();
      } else if (n < 0 && errno == EINTR) {
        continue;
      } else if (n < 0 && errno != EAGAIN) {
        c.dead = true;
        return;
      } else {
        break;
      }
    }
  }
  if (bytes.empty()) return;
  if (c.out.size() + bytes.size() > options.maxOutputBytes) {
    clientsDropped.fetch_add(1, std::memory_order_relaxed);
    spdlog::warn(
        "health server: dropping a client that does not read its replies ({} bytes queued)",
        c.out.size());
    c.dead = true;
    return;
  }
  c.out.append(bytes);
  c.writing = true;
}

void HealthServer::Impl::flush(Client& c) {
  while (!c.out.empty()) {
    const ssize_t n = send(c.fd.get(), c.out.data(), c.out.size(), MSG_NOSIGNAL | MSG_DONTWAIT);
    if (n > 0) {
      c.out.erase(0, static_cast<std::size_t>(n));
      c.lastActivityNs = monotonicNs();
    } else if (n < 0 && errno == EINTR) {
      continue;
    } else {
      if (n < 0 && errno != EAGAIN) c.dead = true;
      return;
    }
  }
  c.writing = false;
}

void HealthServer::Impl::updateInterest(Client& c) {
  epoll_event ev{};
  ev.events = (c.reading ? EPOLLIN : 0u) | (c.writing ? EPOLLOUT : 0u);
  ev.data.fd = c.fd.get();
  if (epoll_ctl(epollFd.get(), EPOLL_CTL_MOD, c.fd.get(), &ev) != 0) c.dead = true;
}

void HealthServer::Impl::closeClient(int fd) {
  // close() removes the descriptor from the epoll set.
  clients.erase(fd);
  clientsNow.store(clients.size(), std::memory_order_relaxed);
}

void HealthServer::Impl::sweep(std::int64_t nowNs) {
  const std::int64_t idleNs = static_cast<std::int64_t>(options.idleTimeout.count()) * 1'000'000;
  std::vector<int> expired;
  for (auto& [fd, c] : clients) {
    if (c->closing && nowNs - c->closingSinceNs > kClosingGraceNs) {
      expired.push_back(fd);
    } else if (nowNs - c->lastActivityNs > idleNs) {
      clientsTimedOut.fetch_add(1, std::memory_order_relaxed);
      expired.push_back(fd);
    }
  }
  for (int fd : expired) closeClient(fd);
  if (listenPaused) {
    epoll_event ev{};
    ev.events = EPOLLIN;
    ev.data.fd = listenFd.get();
    if (epoll_ctl(epollFd.get(), EPOLL_CTL_ADD, listenFd.get(), &ev) == 0) listenPaused = false;
  }
}

}  // namespace alignd
