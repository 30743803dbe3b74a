#include "drivers/gpio/gpio_trigger.h"

#include <gpiod.h>
#include <poll.h>
#include <sys/eventfd.h>
#include <sys/timerfd.h>
#include <unistd.h>

#include <cerrno>
#include <cmath>
#include <cstring>
#include <utility>

#include "daemon/core/clock.h"

namespace alignd {

namespace {

constexpr const char* kConsumer = "alignd";
constexpr std::int64_t kNsPerSecond = 1'000'000'000;
constexpr int kSlavePollTimeoutMs = 200;

std::string errnoText(int err) {
  return std::strerror(err);
}

std::int64_t toNs(const timespec& ts) {
  return static_cast<std::int64_t>(ts.tv_sec) * kNsPerSecond + ts.tv_nsec;
}

std::int64_t absDiff(std::int64_t a, std::int64_t b) {
  return a > b ? a - b : b - a;
}

}  // namespace

GpioTrigger::GpioTrigger(GpioTriggerOptions options)
    : options_(std::move(options)), log_(options_.logCapacity) {}

GpioTrigger::~GpioTrigger() {
  stop();
  close();
}

std::string GpioTrigger::name() const {
  std::string line =
      options_.lineOffset >= 0 ? std::to_string(options_.lineOffset) : options_.lineName;
  return "gpio:" + (options_.chip.empty() ? std::string("*") : options_.chip) + ":" + line;
}

std::int64_t GpioTrigger::periodNs() const {
  if (options_.mode != GpioTriggerOptions::Mode::kMaster || options_.rateHz <= 0) return 0;
  return static_cast<std::int64_t>(std::llround(1e9 / options_.rateHz));
}

Status GpioTrigger::open() {
  if (chip_ != nullptr) return Status::error(name() + ": already open");
  if (options_.lineOffset < 0 && options_.lineName.empty()) {
    return Status::error(name() + ": line: give an offset (>= 0) or a name");
  }
  if (options_.mode == GpioTriggerOptions::Mode::kMaster) {
    if (!(options_.rateHz > 0.0 && options_.rateHz <= 10000.0)) {
      return Status::error(name() + ": rate_hz: must be in (0, 10000], is " +
                           std::to_string(options_.rateHz));
    }
    if (options_.pulseWidthNs <= 0 || options_.pulseWidthNs >= periodNs()) {
      return Status::error(name() + ": pulse_width_ns: must be > 0 and shorter than the period (" +
                           std::to_string(periodNs()) + " ns), is " +
                           std::to_string(options_.pulseWidthNs));
    }
  }

  if (!options_.chip.empty()) {
    chip_ = gpiod_chip_open_lookup(options_.chip.c_str());
    if (chip_ == nullptr) {
      return Status::error(name() + ": cannot open GPIO chip '" + options_.chip +
                           "': " + errnoText(errno));
    }
    line_ = options_.lineOffset >= 0
                ? gpiod_chip_get_line(chip_, static_cast<unsigned>(options_.lineOffset))
                : gpiod_chip_find_line(chip_, options_.lineName.c_str());
  } else if (options_.lineOffset < 0) {
    line_ = gpiod_line_find(options_.lineName.c_str());
    if (line_ != nullptr) chip_ = gpiod_line_get_chip(line_);
  }
  if (line_ == nullptr) {
    const int err = errno;
    Status s = Status::error(
        name() + ": no such GPIO line" +
        (options_.chip.empty() ? std::string(" on any chip") : " on chip '" + options_.chip + "'") +
        (err != 0 && err != ENOENT ? ": " + errnoText(err) : ""));
    close();
    return s;
  }

  const int flags = options_.activeLow ? GPIOD_LINE_REQUEST_FLAG_ACTIVE_LOW : 0;
  int rc = 0;
  if (options_.mode == GpioTriggerOptions::Mode::kMaster) {
    rc = gpiod_line_request_output_flags(line_, kConsumer, flags, 0);
  } else if (options_.risingEdge) {
    rc = gpiod_line_request_rising_edge_events_flags(line_, kConsumer, flags);
  } else {
    rc = gpiod_line_request_falling_edge_events_flags(line_, kConsumer, flags);
  }
  if (rc != 0) {
    Status s = Status::error(
        name() + ": cannot request the line as " +
        (options_.mode == GpioTriggerOptions::Mode::kMaster ? "output" : "edge-event input") +
        ": " + errnoText(errno));
    close();
    return s;
  }

  stopFd_ = eventfd(0, EFD_CLOEXEC | EFD_NONBLOCK);
  if (options_.mode == GpioTriggerOptions::Mode::kMaster) {
    timerFd_ = timerfd_create(CLOCK_MONOTONIC, TFD_CLOEXEC);
  }
  if (stopFd_ < 0 || (options_.mode == GpioTriggerOptions::Mode::kMaster && timerFd_ < 0)) {
    Status s = Status::error(name() + ": cannot create eventfd/timerfd: " + errnoText(errno));
    close();
    return s;
  }
  return Status::ok();
}

void GpioTrigger::close() {
  if (timerFd_ >= 0) ::close(timerFd_);
  if (stopFd_ >= 0) ::close(stopFd_);
  timerFd_ = stopFd_ = -1;
  if (line_ != nullptr && gpiod_line_is_requested(line_)) gpiod_line_release(line_);
  line_ = nullptr;
  if (chip_ != nullptr) gpiod_chip_close(chip_);
  chip_ = nullptr;
}

Status GpioTrigger::start() {
  if (line_ == nullptr) return Status::error(name() + ": start() before open()");
  if (running_) return Status::error(name() + ": already running");
  if (lost()) return Status::error(name() + ": the GPIO chip is gone: " + lostReason_);
  std::uint64_t drain = 0;
  [[maybe_unused]] auto n = ::read(stopFd_, &drain, sizeof drain);  // clear an old stop
  running_ = true;
  if (options_.mode == GpioTriggerOptions::Mode::kMaster) {
    thread_ = std::thread([this] { runMaster(); });
  } else {
    thread_ = std::thread([this] { runSlave(); });
  }
  return Status::ok();
}

void GpioTrigger::stop() {
  if (!running_) return;
  const std::uint64_t one = 1;
  [[maybe_unused]] auto n = ::write(stopFd_, &one, sizeof one);
  if (thread_.joinable()) thread_.join();
  running_ = false;
}

void GpioTrigger::runMaster() {
  const std::int64_t period = periodNs();
  // Sleeps until an absolute CLOCK_MONOTONIC time; false when stop() was called.
  auto sleepUntil = [this](std::int64_t t) {
    itimerspec spec{};
    spec.it_value.tv_sec = static_cast<time_t>(t / kNsPerSecond);
    spec.it_value.tv_nsec = static_cast<long>(t % kNsPerSecond);
    if (timerfd_settime(timerFd_, TFD_TIMER_ABSTIME, &spec, nullptr) != 0) return false;
    pollfd fds[2] = {{timerFd_, POLLIN, 0}, {stopFd_, POLLIN, 0}};
    for (;;) {
      const int rc = ::poll(fds, 2, -1);
      if (rc < 0 && errno == EINTR) continue;
      if (rc < 0 || (fds[1].revents & POLLIN) != 0) return false;
      if ((fds[0].revents & POLLIN) != 0) {
        std::uint64_t expirations = 0;
        [[maybe_unused]] auto n = ::read(timerFd_, &expirations, sizeof expirations);
        return true;
      }
    }
  };
  // False when the chip is gone (the thread then ends).
  auto setLine = [this](int value) {
    if (gpiod_line_set_value(line_, value) == 0) return true;
    const int err = errno;
    setErrors_.fetch_add(1, std::memory_order_relaxed);
    if (err == ENODEV || err == ENXIO) {
      markLost("setting the line: " + errnoText(err));
      return false;
    }
    return true;
  };

  // The first pulse one period from now: the cameras see a clean low first.
  const std::int64_t origin = monotonicNs() + period;
  std::int64_t slot = 0;
  for (;;) {
    const std::int64_t rise = origin + slot * period;
    if (!sleepUntil(rise)) break;
    const std::int64_t before = monotonicNs();
    if (!setLine(1)) return;
    const std::int64_t after = monotonicNs();
    log_.record(before + (after - before) / 2);
    pulses_.fetch_add(1, std::memory_order_relaxed);
    const bool keepGoing = sleepUntil(rise + options_.pulseWidthNs);
    if (!setLine(0)) return;
    if (!keepGoing) break;
    ++slot;
    // Late by a period or more (a stalled host): skip to the next slot ahead.
    const std::int64_t now = monotonicNs();
    if (now > origin + slot * period) {
      const std::int64_t next = (now - origin) / period + 1;
      missedSlots_.fetch_add(static_cast<std::uint64_t>(next - slot), std::memory_order_relaxed);
      slot = next;
    }
    // A late pulse must not be followed closely by an on-time one: a camera
    // still reading out would miss it, and the two would be hard to tell
    // apart when labelling frames. Keep at least half a period between rises.
    while (origin + slot * period < before + period / 2) {
      missedSlots_.fetch_add(1, std::memory_order_relaxed);
      ++slot;
    }
  }
  setLine(0);
}

void GpioTrigger::runSlave() {
  const int lineFd = gpiod_line_event_get_fd(line_);
  pollfd fds[2] = {{lineFd, POLLIN, 0}, {stopFd_, POLLIN, 0}};
  gpiod_line_event events[16];
  for (;;) {
    // The timeout makes the line's state be asked again: a chip removed while
    // nobody waits on it polls as POLLHUP | POLLERR only on the next poll().
    const int rc = ::poll(fds, 2, kSlavePollTimeoutMs);
    if (rc < 0 && errno == EINTR) continue;
    if (rc < 0 || (fds[1].revents & POLLIN) != 0) break;
    if (rc == 0) continue;
    if ((fds[0].revents & (POLLERR | POLLHUP | POLLNVAL)) != 0) {
      readErrors_.fetch_add(1, std::memory_order_relaxed);
      markLost("the line's event file reports POLLHUP/POLLERR");
      break;
    }
    if ((fds[0].revents & POLLIN) == 0) continue;
    const int n = gpiod_line_event_read_fd_multiple(lineFd, events, 16);
    if (n < 0) {
      const int err = errno;
      readErrors_.fetch_add(1, std::memory_order_relaxed);
      if (err == ENODEV || err == ENXIO) {
        markLost("reading edge events: " + errnoText(err));
        break;
      }
      continue;
    }
    for (int i = 0; i < n; ++i) {
      std::int64_t t = toNs(events[i].ts);
      // Kernels before 5.7 stamp line events with CLOCK_REALTIME: move those
      // to CLOCK_MONOTONIC, which is what the frames are matched in.
      const std::int64_t mono = monotonicNs();
      const std::int64_t real = realtimeNs();
      if (absDiff(t, real) < absDiff(t, mono)) {
        t -= real - mono;
        realtimeStamps_.fetch_add(1, std::memory_order_relaxed);
      }
      log_.record(t);
      events_.fetch_add(1, std::memory_order_relaxed);
    }
  }
}

void GpioTrigger::markLost(std::string reason) {
  lostReason_ = std::move(reason);
  lost_.store(true, std::memory_order_release);
}

std::string GpioTrigger::lostReason() const {
  return lost() ? lostReason_ : std::string();
}

SourceCounters GpioTrigger::counters() const {
  return {
      {"pulses", pulses_.load(std::memory_order_relaxed)},
      {"events", events_.load(std::memory_order_relaxed)},
      {"missed_slots", missedSlots_.load(std::memory_order_relaxed)},
      {"set_errors", setErrors_.load(std::memory_order_relaxed)},
      {"read_errors", readErrors_.load(std::memory_order_relaxed)},
      {"realtime_stamps", realtimeStamps_.load(std::memory_order_relaxed)},
      {"lost", lost() ? 1u : 0u},
  };
}

}  // namespace alignd
