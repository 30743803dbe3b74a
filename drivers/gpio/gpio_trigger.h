#pragma once

#include <atomic>
#include <cstddef>
#include <cstdint>
#include <string>
#include <thread>

#include "daemon/core/status.h"
#include "daemon/pipeline/frame_source.h"
#include "drivers/gpio/rig_trigger.h"
#include "drivers/gpio/trigger_log.h"

struct gpiod_chip;
struct gpiod_line;

namespace alignd {

struct GpioTriggerOptions {
  enum class Mode : std::uint8_t {
    kMaster,  // this host drives the cameras' trigger input
    kSlave,   // a camera (or an external clock) drives a strobe line we listen to
  };
  Mode mode = Mode::kMaster;
  // The GPIO chip: a name ("gpiochip0"), a path ("/dev/gpiochip0"), a label or
  // a number, as gpiod_chip_open_lookup() takes them. Empty: the line is
  // looked up by name across all chips.
  std::string chip;
  // The line: its offset on the chip (>= 0), else its name.
  int lineOffset = -1;
  std::string lineName;
  // Master: pulses per second and the time the line stays high per pulse.
  double rateHz = 10.0;
  std::int64_t pulseWidthNs = 1'000'000;
  // Slave: which edge of the strobe is the frame's edge.
  bool risingEdge = true;
  // The line is active low (the pulse drives it low; the strobe's active edge
  // is a falling one on the wire).
  bool activeLow = false;
  std::size_t logCapacity = 1024;
};

// A hardware trigger line through libgpiod (character device, v1 uAPI).
//
// Master mode: a thread of its own drives the line high for `pulseWidthNs` at
// `rateHz`, on a grid of absolute CLOCK_MONOTONIC times (timerfd with
// TFD_TIMER_ABSTIME), so that the period does not drift with wake-up latency.
// Each rising edge is timestamped right after the line was set and numbered
// (its trigger id). A wake-up later than one whole period skips the missed
// slots (counted) rather than bursting pulses, and a rise never follows the
// previous one by less than half a period (the slot is skipped, counted).
// Slave mode: the thread waits for edge events on the strobe line and records
// the kernel's event timestamps (CLOCK_MONOTONIC on Linux >= 5.7; older
// kernels stamp CLOCK_REALTIME, which is detected and converted) with ids in
// arrival order. The v1 uAPI has no event sequence numbers, so an overflow of
// the kernel's event FIFO cannot be seen here.
//
// Camera sources ask log().closest(t, tolerance) to label frames.
//
// A chip that goes away while running (gpio-sim taken down, a USB GPIO
// expander unplugged) ends the thread: lost() turns true and lostReason() says
// why; the counters keep what happened before. stop() still cleans up.
//
// State machine: created -> open() -> opened -> start() -> running -> stop()
// -> stopped (start() may follow again). Out-of-order calls return an error.
// Thread safety: open/start/stop from the control thread; log() and
// counters() from any thread. The trigger owns its chip handle, line request
// and thread; the log lives as long as the trigger.
class GpioTrigger final : public RigTrigger {
 public:
  explicit GpioTrigger(GpioTriggerOptions options);
  ~GpioTrigger() override;
  GpioTrigger(const GpioTrigger&) = delete;
  GpioTrigger& operator=(const GpioTrigger&) = delete;

  // Opens the chip, finds the line and requests it (output driven inactive, or
  // edge events). Errors name the chip, the line and the reason.
  Status open() override;
  Status start() override;
  void stop() override;

  const TriggerLog& log() const override { return log_; }
  // Nominal trigger period (master), 0 in slave mode.
  std::int64_t periodNs() const;
  std::string name() const override;  // e.g. "gpio:gpiochip0:12"
  // "pulses" / "events", "missed_slots", "set_errors", "read_errors",
  // "realtime_stamps", "lost" (0 or 1).
  SourceCounters counters() const override;
  // The line's chip went away while running (see above). Any thread.
  bool lost() const override { return lost_.load(std::memory_order_acquire); }
  // Why, once lost() is true; "" before. Control thread, after lost() or stop().
  std::string lostReason() const override;

 private:
  void runMaster();
  void runSlave();
  void close();
  void markLost(std::string reason);

  GpioTriggerOptions options_;
  TriggerLog log_;
  gpiod_chip* chip_ = nullptr;
  gpiod_line* line_ = nullptr;
  int stopFd_ = -1;   // eventfd: written by stop(), polled by the thread
  int timerFd_ = -1;  // master pacing
  bool running_ = false;
  std::thread thread_;
  std::atomic<std::uint64_t> pulses_{0};
  std::atomic<std::uint64_t> events_{0};
  std::atomic<std::uint64_t> missedSlots_{0};
  std::atomic<std::uint64_t> setErrors_{0};
  std::atomic<std::uint64_t> readErrors_{0};
  std::atomic<std::uint64_t> realtimeStamps_{0};
  std::atomic<bool> lost_{false};
  std::string lostReason_;  // written by the thread before lost_ is set
};

}  // namespace alignd
