#include "daemon/telemetry/boot_clock.h"

namespace alignd {

void BootClock::observe(std::int64_t receiptNs, std::int64_t bootNs) {
  if (count_ > 0 && bootNs < lastBootNs_ - 1'000'000'000) {
    count_ = 0;
    ++resets_;
  }
  lastBootNs_ = bootNs;
  const std::int64_t offset = receiptNs - bootNs;
  // Candidates that are larger than the new one can never be the minimum again.
  while (count_ > 0 && at(count_ - 1).offsetNs >= offset) --count_;
  if (count_ == kMaxCandidates) {
    head_ = (head_ + 1) % kMaxCandidates;
    --count_;
  }
  at(count_) = {receiptNs, offset};
  ++count_;
  // The window's start: drop candidates received before it (the new one stays).
  while (count_ > 1 && candidates_[head_].receiptNs < receiptNs - windowNs_) {
    head_ = (head_ + 1) % kMaxCandidates;
    --count_;
  }
}

}  // namespace alignd
