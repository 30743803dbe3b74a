#include "daemon/pipeline/latency_window.h"

#include <algorithm>

namespace alignd {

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
