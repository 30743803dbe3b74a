#pragma once

#include <array>
#include <atomic>
#include <cstddef>
#include <cstdint>

namespace alignd {

// The last kSize samples of a duration (ns), for percentiles in health.
//
// Thread safety: one writer thread calls add(); any thread may call
// percentiles(), which reads a possibly slightly torn but always valid window
// (each slot is an atomic). A copy is such a read, slot by slot: a stage's
// statistics struct holds its window and copies as a whole (RelaxedValue).
class LatencyWindow {
 public:
  static constexpr std::size_t kSize = 512;

  LatencyWindow() = default;
  LatencyWindow(const LatencyWindow& other) { *this = other; }
  LatencyWindow& operator=(const LatencyWindow& other);

  void add(std::int64_t ns) {
    const auto i = count_.load(std::memory_order_relaxed);
    slots_[i % kSize].store(ns, std::memory_order_relaxed);
    count_.store(i + 1, std::memory_order_release);
    sum_.fetch_add(ns, std::memory_order_relaxed);
  }

  struct Summary {
    std::uint64_t count = 0;  // samples ever added
    double meanMs = 0.0;      // over all samples ever added
    double p50Ms = 0.0;       // over the window
    double p99Ms = 0.0;
    double maxMs = 0.0;
  };
  Summary summary() const;

 private:
  std::array<std::atomic<std::int64_t>, kSize> slots_{};
  std::atomic<std::uint64_t> count_{0};
  std::atomic<std::int64_t> sum_{0};
};

}  // namespace alignd
