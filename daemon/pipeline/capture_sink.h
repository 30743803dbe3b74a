#pragma once

#include <atomic>
#include <cstdint>
#include <functional>
#include <string>

#include "daemon/core/frame_pool.h"
#include "daemon/core/spsc_queue.h"
#include "daemon/core/wakeup.h"
#include "daemon/pipeline/frame_source.h"

namespace alignd {

// One camera's counters on the frame path. Written with relaxed atomics by the
// camera's capture thread (unmatched: by the pairing thread), read from any
// thread; the pipeline's snapshot, and through it health and the run summary,
// read them from here.
struct CaptureStats {
  std::atomic<std::uint64_t> delivered{0};        // frames handed over by the source
  std::atomic<std::uint64_t> droppedNoBuffer{0};  // pool empty
  std::atomic<std::uint64_t> droppedQueueFull{0};
  std::atomic<std::uint64_t> notOk{0};      // delivered with a status other than ok
  std::atomic<std::uint64_t> unmatched{0};  // found no partners in pairing
  std::atomic<std::int64_t> lastFrameMonoNs{0};
  std::atomic<bool> ended{false};
};

// Frames a source dropped itself, never delivered, from its own counters
// (SourceCounters). Beside the pipeline's drops they account for every frame
// the device was asked for: frames delivered + every drop.
struct SourceDrops {
  // Not whole: V4L2 "incomplete"; every Aravis buffer status but success
  // (missing packets, timeout, size mismatch, aborted, wrong packet id, other).
  std::uint64_t incomplete = 0;
  std::uint64_t missingPackets = 0;  // of incomplete: Aravis drop_missing_packets
  std::uint64_t timeout = 0;         // of incomplete: Aravis drop_timeout
  // Other causes: a format the pool does not hold, a gap in the V4L2 sequence.
  std::uint64_t other = 0;
  std::uint64_t total() const { return incomplete + other; }
};
SourceDrops sourceDropsOf(const SourceCounters& counters);

// The pipeline's end of one camera's hand-off: frames from the camera's pool,
// delivered into its capture queue.
//
// Thread safety: acquire/deliver/discard/endOfStream on that source's capture
// thread only (one producer per capture queue); release() from any one stage
// thread at a time (the pool's release is thread-safe). The pool, the queue
// and the stop flag are borrowed and outlive the sink.
class CaptureSink final : public FrameSink {
 public:
  using EndCallback = std::function<void(int camera, const std::string& reason, bool error)>;
  CaptureSink(int camera, FramePool& pool, SpscQueue<Frame*>& queue, OverflowPolicy overflow,
              const std::atomic<bool>& stopRequested, EndCallback onEnd)
      : camera_(camera),
        pool_(pool),
        queue_(queue),
        overflow_(overflow),
        stopRequested_(stopRequested),
        onEnd_(std::move(onEnd)) {}

  Frame* acquire() override;
  void deliver(Frame* frame) override;
  void discard(Frame* frame) override { release(frame); }
  void endOfStream(const std::string& reason, bool error) override;

  // Returns a frame of this camera to its pool and wakes a waiting acquire().
  void release(Frame* frame) {
    pool_.release(frame);
    freed_.notify();
  }
  CaptureStats& stats() { return stats_; }
  const CaptureStats& stats() const { return stats_; }

 private:
  const int camera_;
  FramePool& pool_;
  SpscQueue<Frame*>& queue_;
  const OverflowPolicy overflow_;
  const std::atomic<bool>& stopRequested_;
  EndCallback onEnd_;
  Wakeup freed_;  // a raw frame of this camera went back to the pool
  CaptureStats stats_;
};

}  // namespace alignd
