#pragma once

#include <atomic>
#include <cstddef>
#include <cstdint>
#include <memory>

namespace alignd {

// One trigger pulse: its number and when its active edge happened.
struct TriggerEvent {
  std::int64_t id = -1;          // 0, 1, 2, ... in the order the edges happened
  std::int64_t monotonicNs = 0;  // CLOCK_MONOTONIC of the edge
};

// The recent trigger edges of one trigger line, so that camera sources can
// label each frame with the pulse that exposed it ("which pulse is closest to
// this frame's timestamp?").
//
// A fixed ring of `capacity` slots allocated at construction; edge n lives in
// slot n % capacity until edge n + capacity overwrites it. Each slot carries
// its id, so a reader that raced with an overwrite sees the mismatch and
// ignores that slot (a per-slot sequence check, no lock).
//
// Thread safety: record() from one thread only (the trigger's own thread);
// closest(), latest() and count() from any threads concurrently. Lock-free,
// allocation-free after construction.
class TriggerLog {
 public:
  explicit TriggerLog(std::size_t capacity = 1024);
  TriggerLog(const TriggerLog&) = delete;
  TriggerLog& operator=(const TriggerLog&) = delete;

  // Appends an edge; edges must come in time order. Returns its id.
  std::int64_t record(std::int64_t monotonicNs);

  // The edge nearest to `monotonicNs` among those still held, if it lies within
  // `toleranceNs` of it; id -1 otherwise.
  TriggerEvent closest(std::int64_t monotonicNs, std::int64_t toleranceNs) const;
  // The newest edge, id -1 when there is none.
  TriggerEvent latest() const;
  // Edges recorded so far (the next id).
  std::int64_t count() const { return count_.load(std::memory_order_acquire); }
  std::size_t capacity() const { return capacity_; }
  // The edge with this id if it is still held, id -1 otherwise.
  TriggerEvent at(std::int64_t id) const;

 private:
  struct Slot {
    std::atomic<std::int64_t> id{-1};
    std::atomic<std::int64_t> monotonicNs{0};
  };
  // Reads slot of `id` consistently; false if it was overwritten meanwhile.
  bool read(std::int64_t id, std::int64_t* monotonicNs) const;

  std::size_t capacity_;
  std::unique_ptr<Slot[]> slots_;
  std::atomic<std::int64_t> count_{0};
};

}  // namespace alignd
