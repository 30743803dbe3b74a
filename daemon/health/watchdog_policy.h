#pragma once

#include <atomic>
#include <chrono>
#include <cstdint>

namespace alignd {

// Decides whether the daemon has earned a WATCHDOG=1: only while frame pairs
// really flow. A daemon whose cameras are gone or whose pipeline is stuck
// stops pinging, and systemd restarts it after WatchdogSec.
//
// The writer stage calls onPairWritten() for every pair it completes (also
// when recording is paused and the pair is aligned but not stored: the
// pipeline flows). A periodic task calls shouldPing() every pingPeriod() and
// sends WATCHDOG=1 when it says so. Until the first pair, the time of arm()
// (or construction) counts as the last pair: startup gets one stall limit of
// grace, not forever.
//
// Thread safety: onPairWritten() is wait-free (an atomic max) and may be
// called from any thread, on the frame path. shouldPing(), arm() and the
// counters from the one periodic task.
class WatchdogPolicy {
 public:
  // stallLimit: how long without a pair still counts as flowing; normally the
  // watchdog interval itself.
  WatchdogPolicy(std::chrono::nanoseconds stallLimit, std::int64_t startNs)
      : stallLimitNs_(stallLimit.count()), lastPairNs_(startNs) {}

  // How often to ask: a third of the watchdog interval, so that one late
  // tick does not cost the deadline.
  static std::chrono::nanoseconds pingPeriod(std::chrono::nanoseconds watchdogInterval) {
    return watchdogInterval / 3;
  }

  // Restarts the grace (after a deliberate pause of the pipeline, a restart of
  // the cameras).
  void arm(std::int64_t nowNs) { lastPairNs_.store(nowNs, std::memory_order_relaxed); }

  void onPairWritten(std::int64_t monotonicNs) {
    std::int64_t seen = lastPairNs_.load(std::memory_order_relaxed);
    // Keep the newest: timestamps taken on another thread can arrive late.
    while (monotonicNs > seen &&
           !lastPairNs_.compare_exchange_weak(seen, monotonicNs, std::memory_order_relaxed)) {
    }
  }

  // True when a pair was written within the stall limit before nowNs.
  bool shouldPing(std::int64_t nowNs) {
    const bool flowing = stalledNs(nowNs) <= stallLimitNs_;
    (flowing ? pings_ : withheld_)++;
    return flowing;
  }

  // Time since the last pair (0 if that pair is newer than nowNs).
  std::int64_t stalledNs(std::int64_t nowNs) const {
    const std::int64_t age = nowNs - lastPairNs_.load(std::memory_order_relaxed);
    return age > 0 ? age : 0;
  }
  std::int64_t lastPairNs() const { return lastPairNs_.load(std::memory_order_relaxed); }
  std::uint64_t pings() const { return pings_; }
  std::uint64_t withheld() const { return withheld_; }

 private:
  std::int64_t stallLimitNs_;
  std::atomic<std::int64_t> lastPairNs_;
  std::uint64_t pings_ = 0;
  std::uint64_t withheld_ = 0;
};

}  // namespace alignd
