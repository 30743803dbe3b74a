#pragma once

#include <atomic>
#include <chrono>
#include <cstddef>
#include <cstdint>
#include <thread>
#include <utility>

// readerwriterqueue annotates its fences for ThreadSanitizer only where the
// compiler has __has_feature (clang; GCC from 14). For GCC 12's TSan the same
// annotations are given here, so that TSan sees the queue's happens-before.
#if defined(__SANITIZE_THREAD__) && !defined(__has_feature) && !defined(AE_TSAN_ANNOTATE_RELEASE)
namespace moodycamel {
inline int ae_tsan_global;
}
extern "C" void AnnotateHappensBefore(const char*, int, void*);
extern "C" void AnnotateHappensAfter(const char*, int, void*);
#define AE_TSAN_ANNOTATE_RELEASE() \
  AnnotateHappensBefore(__FILE__, __LINE__, static_cast<void*>(&::moodycamel::ae_tsan_global))
#define AE_TSAN_ANNOTATE_ACQUIRE() \
  AnnotateHappensAfter(__FILE__, __LINE__, static_cast<void*>(&::moodycamel::ae_tsan_global))
#endif
#include <readerwriterqueue/readerwriterqueue.h>

#include "daemon/core/wakeup.h"

namespace alignd {

// What a producer does when the queue is full.
enum class OverflowPolicy : std::uint8_t {
  kDropNewest,  // the item being pushed is refused and counted (live capture: never stall)
  kBlock,       // the producer waits for space (replay as fast as possible: lose nothing)
};

const char* toString(OverflowPolicy policy);

struct QueueCounters {
  std::uint64_t pushed = 0;
  std::uint64_t dropped = 0;
  std::size_t depth = 0;
  std::size_t highWater = 0;
  std::size_t capacity = 0;
};

// A bounded single-producer/single-consumer queue between two pipeline stages,
// built on moodycamel::ReaderWriterQueue (Debian libreaderwriterqueue-dev).
//
// Invariant: exactly one thread calls push() and exactly one thread calls
// tryPop(); the storage is allocated once in the constructor, so neither call
// allocates. The producer owns the tail index and the consumer the head index
// (inside ReaderWriterQueue, on separate cache lines); counters are atomics
// written by one side and read by anyone (health).
//
// push() applies the queue's OverflowPolicy and never blocks under
// kDropNewest. On kDropped the item is NOT taken: the caller still owns it
// (e.g. must return a frame to its pool).
template <typename T>
class SpscQueue {
 public:
  enum class PushResult : std::uint8_t { kPushed, kDropped, kClosed };

  SpscQueue(std::size_t capacity, OverflowPolicy policy, Wakeup* consumerWakeup = nullptr)
      : queue_(capacity), capacity_(capacity), policy_(policy), wakeup_(consumerWakeup) {}

  // Producer side.
  PushResult push(T item) {
    for (;;) {
      // Read before the attempt, so that a pop after a failed attempt is not missed.
      const std::uint32_t seen = space_.epoch();
      // Reserve a slot first: depth_ never falls below the number of queued
      // items, so the consumer's decrement cannot underflow it.
      const auto before = depth_.fetch_add(1, std::memory_order_relaxed);
      if (before < capacity_) {
        // Cannot fail: ReaderWriterQueue holds at least capacity_ items and
        // fewer than capacity_ are queued.
        const bool ok = queue_.try_enqueue(std::move(item));
        (void)ok;
        if (before + 1 > highWater_.load(std::memory_order_relaxed)) {
          highWater_.store(before + 1, std::memory_order_relaxed);
        }
        pushed_.fetch_add(1, std::memory_order_relaxed);
        if (wakeup_ != nullptr) wakeup_->notify();
        return PushResult::kPushed;
      }
      depth_.fetch_sub(1, std::memory_order_relaxed);
      if (policy_ == OverflowPolicy::kDropNewest) {
        dropped_.fetch_add(1, std::memory_order_relaxed);
        return PushResult::kDropped;
      }
      if (closed_.load(std::memory_order_acquire)) return PushResult::kClosed;
      // kBlock: sleep until the consumer frees a slot (or close()); the timeout
      // only bounds a wait whose wake-up was missed, it is not a poll.
      space_.waitFor(seen, std::chrono::milliseconds(50));
    }
  }

  // Consumer side.
  bool tryPop(T& out) {
    if (!queue_.try_dequeue(out)) return false;
    depth_.fetch_sub(1, std::memory_order_relaxed);
    if (policy_ == OverflowPolicy::kBlock) space_.notify();
    if (spaceWakeup_ != nullptr) spaceWakeup_->notify();
    return true;
  }
  const T* peek() const { return queue_.peek(); }

  // Ends a blocked push() (shutdown). Items already queued stay poppable.
  void close() {
    closed_.store(true, std::memory_order_release);
    space_.notify();
  }

  std::size_t depth() const { return depth_.load(std::memory_order_relaxed); }
  std::size_t capacity() const { return capacity_; }
  OverflowPolicy policy() const { return policy_; }
  QueueCounters counters() const {
    return {pushed_.load(std::memory_order_relaxed), dropped_.load(std::memory_order_relaxed),
            depth(), highWater_.load(std::memory_order_relaxed), capacity_};
  }
  // Optional: notified whenever the consumer frees a slot.
  void setSpaceWakeup(Wakeup* w) { spaceWakeup_ = w; }

 private:
  moodycamel::ReaderWriterQueue<T> queue_;
  const std::size_t capacity_;
  const OverflowPolicy policy_;
  Wakeup* wakeup_;
  Wakeup* spaceWakeup_ = nullptr;
  Wakeup space_;  // a blocked producer (kBlock) sleeps on it; tryPop() and close() notify
  std::atomic<bool> closed_{false};
  std::atomic<std::size_t> depth_{0};
  std::atomic<std::size_t> highWater_{0};
  std::atomic<std::uint64_t> pushed_{0};
  std::atomic<std::uint64_t> dropped_{0};
};

}  // namespace alignd
