#include "daemon/pipeline/capture_sink.h"

#include <chrono>

#include "daemon/core/clock.h"

namespace alignd {

using namespace std::chrono_literals;

namespace {

std::uint64_t counterOf(const SourceCounters& m, const char* key) {
  const auto it = m.find(key);
  return it == m.end() ? 0 : it->second;
}

}  // namespace

SourceDrops sourceDropsOf(const SourceCounters& m) {
  SourceDrops d;
  d.missingPackets = counterOf(m, "drop_missing_packets");
  d.timeout = counterOf(m, "drop_timeout");
  d.incomplete = counterOf(m, "incomplete") + d.missingPackets + d.timeout;
  for (const char* key :
       {"drop_size_mismatch", "drop_aborted", "drop_wrong_packet_id", "drop_other_status"}) {
    d.incomplete += counterOf(m, key);
  }
  d.other = counterOf(m, "dropped_format_mismatch") + counterOf(m, "dropped_sequence_gap");
  return d;
}

Frame* CaptureSink::acquire() {
  for (;;) {
    const auto seen = freed_.epoch();
    if (Frame* f = pool_.tryAcquire()) return f;
    if (overflow_ == OverflowPolicy::kDropNewest) {
      stats_.droppedNoBuffer.fetch_add(1, std::memory_order_relaxed);
      return nullptr;
    }
    if (stopRequested_.load(std::memory_order_acquire)) return nullptr;
    freed_.waitFor(seen, 20ms);
  }
}

void CaptureSink::deliver(Frame* frame) {
  frame->info.camera = camera_;
  stats_.lastFrameMonoNs.store(
      frame->info.hostMonotonicNs != 0 ? frame->info.hostMonotonicNs : monotonicNs(),
      std::memory_order_relaxed);
  stats_.delivered.fetch_add(1, std::memory_order_relaxed);
  if (frame->info.status != FrameStatus::kOk) {
    // Never aligned: sources count the cause; the frame goes back at once.
    stats_.notOk.fetch_add(1, std::memory_order_relaxed);
    release(frame);
    return;
  }
  const auto r = queue_.push(frame);
  if (r != SpscQueue<Frame*>::PushResult::kPushed) {
    if (r == SpscQueue<Frame*>::PushResult::kDropped) {
      stats_.droppedQueueFull.fetch_add(1, std::memory_order_relaxed);
    }
    release(frame);
  }
}

void CaptureSink::endOfStream(const std::string& reason, bool error) {
  if (stats_.ended.exchange(true)) return;
  onEnd_(camera_, reason, error);
}

}  // namespace alignd
