#include "daemon/core/wakeup.h"

#include <linux/futex.h>
#include <sys/syscall.h>
#include <unistd.h>

#include <ctime>

namespace alignd {

namespace {

long futex(std::atomic<std::uint32_t>* word, int op, std::uint32_t value, const timespec* timeout) {
  static_assert(sizeof(std::atomic<std::uint32_t>) == sizeof(std::uint32_t));
  return syscall(SYS_futex, reinterpret_cast<std::uint32_t*>(word), op, value, timeout, nullptr, 0);
}

}  // namespace

void Wakeup::notify() {
  epoch_.fetch_add(1, std::memory_order_acq_rel);
  // Skip the syscall when nobody sleeps (the common case under load).
  if (waiters_.load(std::memory_order_acquire) != 0) {
    futex(&epoch_, FUTEX_WAKE_PRIVATE, 1, nullptr);
  }
}

void Wakeup::waitFor(std::uint32_t seen, std::chrono::nanoseconds timeout) {
  const auto ns = timeout.count();
  timespec ts{static_cast<time_t>(ns / 1'000'000'000), static_cast<long>(ns % 1'000'000'000)};
  waiters_.fetch_add(1, std::memory_order_acq_rel);
  // The kernel re-checks epoch_ == seen atomically, so a notify() between our
  // caller's check and this call is never lost.
  futex(&epoch_, FUTEX_WAIT_PRIVATE, seen, &ts);
  waiters_.fetch_sub(1, std::memory_order_acq_rel);
}

}  // namespace alignd
