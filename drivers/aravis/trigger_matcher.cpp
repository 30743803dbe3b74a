#include "drivers/aravis/trigger_matcher.h"

#include <algorithm>
#include <cstdlib>
#include <limits>

namespace alignd {

void TriggerMatcher::reset() {
  anchored_ = false;
  lagStreak_ = 0;
  gapCount_ = 0;
  gapNext_ = 0;
}

std::int64_t TriggerMatcher::smallestGap(std::int64_t gap) {
  gaps_[gapNext_] = gap;
  gapNext_ = (gapNext_ + 1) % kOffsetWindow;
  gapCount_ = std::min(gapCount_ + 1, kOffsetWindow);
  return *std::min_element(gaps_.begin(), gaps_.begin() + static_cast<std::ptrdiff_t>(gapCount_));
}

TriggerMatcher::Choice TriggerMatcher::choose(const std::int64_t* sentNs, std::size_t count,
                                              std::int64_t leaderNs, std::int64_t deviceNs) {
  Choice choice;
  const bool haveDevice = deviceNs > 0;
  if (anchored_ && haveDevice && lastDeviceNs_ > 0) {
    const std::int64_t deviceDelta = deviceNs - lastDeviceNs_;
    std::int64_t best = std::numeric_limits<std::int64_t>::max();
    for (std::size_t n = 0; n < count; ++n) {
      const std::int64_t error = std::llabs((sentNs[n] - lastSentNs_) - deviceDelta);
      if (error < best) {
        best = error;
        choice.index = n;
      }
    }
  }
  if (haveDevice) {
    const std::int64_t left = deviceNs + smallestGap(leaderNs - deviceNs);
    std::size_t expected = 0;
    for (std::size_t n = 0; n < count && sentNs[n] <= left; ++n) expected = n;
    if (anchored_ && expected > choice.index) {
      if (++lagStreak_ >= kLagFrames && gapCount_ >= kMinWindow) {
        choice.index = expected;
        choice.reanchored = true;
        ++reanchors_;
        lagStreak_ = 0;
      }
    } else {
      lagStreak_ = 0;
    }
  }
  anchored_ = true;
  lastSentNs_ = sentNs[choice.index];
  lastDeviceNs_ = deviceNs;
  return choice;
}

}  // namespace alignd
