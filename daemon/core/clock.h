#pragma once

#include <cstdint>
#include <ctime>

namespace alignd {

// Nanoseconds on CLOCK_MONOTONIC: for latency, pacing and ages.
inline std::int64_t monotonicNs() {
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<std::int64_t>(ts.tv_sec) * 1'000'000'000 + ts.tv_nsec;
}

// Nanoseconds since the Unix epoch on CLOCK_REALTIME (UTC): the common clock of
// the index, so that the cameras' timestamp columns can be compared.
inline std::int64_t realtimeNs() {
  timespec ts{};
  clock_gettime(CLOCK_REALTIME, &ts);
  return static_cast<std::int64_t>(ts.tv_sec) * 1'000'000'000 + ts.tv_nsec;
}

}  // namespace alignd
