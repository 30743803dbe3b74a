#include "drivers/gpio/trigger_log.h"

#include <stdexcept>

namespace alignd {

TriggerLog::TriggerLog(std::size_t capacity)
    : capacity_(capacity), slots_(std::make_unique<Slot[]>(capacity)) {
  if (capacity == 0) throw std::invalid_argument("TriggerLog needs a capacity of at least 1");
}

std::int64_t TriggerLog::record(std::int64_t monotonicNs) {
  const std::int64_t id = count_.load(std::memory_order_relaxed);
  Slot& slot = slots_[static_cast<std::size_t>(id) % capacity_];
  // Invalidate first, so that a reader never pairs the new time with the old
  // id. Sequentially consistent slot accesses (no stand-alone fences, which
  // ThreadSanitizer cannot model): a reader whose time load sees the new time
  // is ordered after the invalidation, so its second id load sees -1 or later.
  // The cost (a locked store per edge) is nothing at trigger rates.
  slot.id.store(-1, std::memory_order_seq_cst);
  slot.monotonicNs.store(monotonicNs, std::memory_order_seq_cst);
  slot.id.store(id, std::memory_order_seq_cst);
  count_.store(id + 1, std::memory_order_release);
  return id;
}

bool TriggerLog::read(std::int64_t id, std::int64_t* monotonicNs) const {
  const Slot& slot = slots_[static_cast<std::size_t>(id) % capacity_];
  if (slot.id.load(std::memory_order_seq_cst) != id) return false;
  const std::int64_t t = slot.monotonicNs.load(std::memory_order_seq_cst);
  if (slot.id.load(std::memory_order_seq_cst) != id) return false;
  *monotonicNs = t;
  return true;
}

TriggerEvent TriggerLog::at(std::int64_t id) const {
  std::int64_t t = 0;
  if (id < 0 || !read(id, &t)) return {};
  return {id, t};
}

TriggerEvent TriggerLog::latest() const {
  return at(count() - 1);
}

TriggerEvent TriggerLog::closest(std::int64_t monotonicNs, std::int64_t toleranceNs) const {
  const std::int64_t end = count();
  // Keep clear of the slots the writer may be overwriting right now.
  const auto held = static_cast<std::int64_t>(capacity_ > 1 ? capacity_ - 1 : 1);
  std::int64_t lo = end > held ? end - held : 0;
  std::int64_t hi = end;  // search [lo, hi) for the first edge later than t
  std::int64_t t = 0;
  while (lo < hi) {
    const std::int64_t mid = lo + (hi - lo) / 2;
    if (!read(mid, &t)) {
      lo = mid + 1;  // overwritten: it was old, the answer lies later
      continue;
    }
    if (t <= monotonicNs) {
      lo = mid + 1;
    } else {
      hi = mid;
    }
  }
  TriggerEvent best;
  std::int64_t bestDistance = 0;
  for (std::int64_t id : {lo - 1, lo}) {
    if (id < 0 || id >= end || !read(id, &t)) continue;
    const std::int64_t distance = t > monotonicNs ? t - monotonicNs : monotonicNs - t;
    if (distance <= toleranceNs && (best.id < 0 || distance < bestDistance)) {
      best = {id, t};
      bestDistance = distance;
    }
  }
  return best;
}

}  // namespace alignd
