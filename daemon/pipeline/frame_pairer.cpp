#include "daemon/pipeline/frame_pairer.h"

#include <algorithm>

namespace alignd {

FramePairer::FramePairer(const PairingOptions& options) : options_(options) {}

void FramePairer::add(Frame* frame, PairingOutput& out) {
  const int cam = frame->info.camera;
  Ring& ring = rings_[cam];
  if (ring.size == kMaxPending) dropFront(cam, out);
  ring.pushBack(frame);
  newestNs_ = std::max(newestNs_, frame->info.captureNs);
  match(out);
}

void FramePairer::dropFront(int camera, PairingOutput& out) {
  ++unmatched_[camera];
  out.onUnmatched(rings_[camera].popFront());
}

void FramePairer::match(PairingOutput& out) {
  const int n = options_.cameras;
  for (;;) {
    bool allPresent = true;
    for (int c = 0; c < n; ++c) allPresent = allPresent && rings_[c].size > 0;
    if (!allPresent) {
      // Some camera has nothing: frames of the others that waited too long go.
      for (int c = 0; c < n; ++c) {
        while (rings_[c].size > 0 &&
               newestNs_ - rings_[c].front()->info.captureNs > options_.maxWaitNs) {
          dropFront(c, out);
        }
      }
      return;
    }
    bool byTrigger = true;
    for (int c = 0; c < n; ++c) byTrigger = byTrigger && rings_[c].front()->info.triggerId >= 0;

    std::int64_t lo = std::numeric_limits<std::int64_t>::max();
    std::int64_t hi = std::numeric_limits<std::int64_t>::min();
    for (int c = 0; c < n; ++c) {
      const FrameInfo& info = rings_[c].front()->info;
      const std::int64_t key = byTrigger ? info.triggerId : info.captureNs;
      lo = std::min(lo, key);
      hi = std::max(hi, key);
    }
    const std::int64_t slack = byTrigger ? 0 : options_.toleranceNs;
    if (hi - lo <= slack) {
      FrameSet set;
      set.seq = setsMade_++;
      set.cameras = n;
      set.firstReceiptMonoNs = std::numeric_limits<std::int64_t>::max();
      for (int c = 0; c < n; ++c) {
        set.frames[c] = rings_[c].popFront();
        set.firstReceiptMonoNs =
            std::min(set.firstReceiptMonoNs, set.frames[c]->info.hostMonotonicNs);
      }
      set.captureNs = set.frames[0]->info.captureNs;
      out.onSet(set);
      continue;
    }
    // The heads that are too old for the newest head can never be matched.
    for (int c = 0; c < n; ++c) {
      const FrameInfo& info = rings_[c].front()->info;
      const std::int64_t key = byTrigger ? info.triggerId : info.captureNs;
      if (key < hi - slack) dropFront(c, out);
    }
  }
}

void FramePairer::flush(PairingOutput& out) {
  for (int c = 0; c < options_.cameras; ++c) {
    while (rings_[c].size > 0) dropFront(c, out);
  }
}

}  // namespace alignd
