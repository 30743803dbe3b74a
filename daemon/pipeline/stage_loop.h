#pragma once

#include <atomic>
#include <chrono>

#include "daemon/core/spsc_queue.h"
#include "daemon/core/wakeup.h"

namespace alignd {

// The loop every stage thread runs: take the next item from `in` and give it
// to `handle`, sleep on `wake` while there is none, and return once the stage
// upstream is done (`upstreamDone`) and `in` is empty. `handle(T&)` owns the
// item from then on (it forwards or releases it). Allocates nothing.
//
// Thread safety: called on the stage's own thread, the one consumer of `in`.
template <typename T, typename Handle>
void runStage(SpscQueue<T>& in, Wakeup& wake, const std::atomic<bool>& upstreamDone,
              Handle&& handle) {
  using namespace std::chrono_literals;
  for (;;) {
    const auto seen = wake.epoch();
    T item;
    if (!in.tryPop(item)) {
      if (upstreamDone.load(std::memory_order_acquire) && in.depth() == 0) break;
      wake.waitFor(seen, 100ms);
      continue;
    }
    handle(item);
  }
}

}  // namespace alignd
