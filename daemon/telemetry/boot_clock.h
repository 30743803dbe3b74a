#pragma once

#include <array>
#include <cstddef>
#include <cstdint>

namespace alignd {

// Maps the autopilot's time since boot to the host's CLOCK_MONOTONIC.
//
// Each packet that carries a boot time gives one observation of
//   receipt − boot = offset + delay,
// where the delay (serialisation, the link, a router, the host's scheduling)
// is never negative and arrives in bursts: a radio link buffers packets and
// hands several over at once. The estimate is the smallest observation over a
// sliding window of receipt times: the packet that waited least. Its error
// is the least delay in the window (what no receiver can observe: every
// sample is placed that much later than it was taken, so a pose looked up at
// a host time is the pose of that much earlier) plus the two clocks'
// drift over the window (crystals differ by tens of ppm: 30 ppm over 20 s is
// 0.6 ms). A boot time that goes back by more than a second is an autopilot
// that rebooted: the window starts again.
//
// The window keeps a monotone queue of candidates (ascending offsets) in a
// fixed array: O(1) amortised per observation, no allocation. When more than
// kMaxCandidates are held (a window of rising offsets), the oldest are dropped.
//
// Thread safety: one thread (the telemetry thread); not for concurrent use.
class BootClock {
 public:
  static constexpr std::size_t kMaxCandidates = 512;

  explicit BootClock(std::int64_t windowNs = 20'000'000'000) : windowNs_(windowNs) {}

  // One packet: its host receipt time and the boot time it carries.
  void observe(std::int64_t receiptNs, std::int64_t bootNs);

  bool valid() const { return count_ > 0; }
  // receipt − boot of the least-delayed packet in the window.
  std::int64_t offsetNs() const { return valid() ? candidates_[head_].offsetNs : 0; }
  std::int64_t toHost(std::int64_t bootNs) const { return bootNs + offsetNs(); }
  std::int64_t toBoot(std::int64_t hostNs) const { return hostNs - offsetNs(); }
  // How often the autopilot's boot time went back (reboots).
  std::uint64_t resets() const { return resets_; }

 private:
  struct Candidate {
    std::int64_t receiptNs;
    std::int64_t offsetNs;
  };
  Candidate& at(std::size_t i) { return candidates_[(head_ + i) % kMaxCandidates]; }

  std::int64_t windowNs_;
  std::array<Candidate, kMaxCandidates> candidates_{};
  std::size_t head_ = 0, count_ = 0;
  std::int64_t lastBootNs_ = 0;
  std::uint64_t resets_ = 0;
};

}  // namespace alignd
