#pragma once

#include <atomic>
#include <chrono>
#include <cstdint>

namespace alignd {

// Lets a stage thread sleep until one of its producers has pushed something,
// without a mutex: an event counter plus the futex syscall.
//
// Thread safety: notify() from any thread; waitFor() from the one consumer.
// Usage on the consumer side:
//   auto seen = wakeup.epoch();  // before looking at the queues
//   ...drain the queues...
//   if (nothing was there) wakeup.waitFor(seen, timeout);
class Wakeup {
 public:
  std::uint32_t epoch() const { return epoch_.load(std::memory_order_acquire); }
  void notify();
  // Sleeps until the epoch moves past `seen` or the timeout passes.
  void waitFor(std::uint32_t seen, std::chrono::nanoseconds timeout);

 private:
  std::atomic<std::uint32_t> epoch_{0};
  std::atomic<std::uint32_t> waiters_{0};
};

}  // namespace alignd
