#include "daemon/pipeline/latency_window.h"

#include <algorithm>

namespace alignd {

LatencyWindow& LatencyWindow::operator=(const LatencyWindow& other) {
  if (this == &other) return *this;
  // The count last (acquire/release): a reader of the copy sees slots at least
  // as new as the count says.
  const auto count = other.count_.load(std::memory_order_acquire);
  for (std::size_t i = 0; i < kSize; ++i) {
    slots_[i].store(other.slots_[i].load(std::memory_order_relaxed), std::memory_order_relaxed);
  }
  sum_.store(other.sum_.load(std::memory_order_relaxed), std::memory_order_relaxed);
  count_.store(count, std::memory_order_release);
  return *this;
}

LatencyWindow::Summary LatencyWindow::summary() const {
  Summary s;
  s.count = count_.load(std::memory_order_acquire);
  if (s.count == 0) return s;
  s.meanMs = static_cast<double>(sum_.load(std::memory_order_relaxed)) / 1e6 /
             static_cast<double>(s.count);
  const std::size_t n = std::min<std::uint64_t>(s.count, kSize);
  std::array<std::int64_t, kSize> copy{};
  for (std::size_t i = 0; i < n; ++i) copy[i] = slots_[i].load(std::memory_order_relaxed);
  std::sort(copy.begin(), copy.begin() + static_cast<std::ptrdiff_t>(n));
  auto at = [&](double q) {
    const auto k = static_cast<std::size_t>(q * static_cast<double>(n - 1) + 0.5);
    return static_cast<double>(copy[k]) / 1e6;
  };
  s.p50Ms = at(0.50);
  s.p99Ms = at(0.99);
  s.maxMs = static_cast<double>(copy[n - 1]) / 1e6;
  return s;
}

}  // namespace alignd
