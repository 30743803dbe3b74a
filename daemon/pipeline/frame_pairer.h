#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <limits>

#include "daemon/core/frame.h"
#include "daemon/core/frame_set.h"

namespace alignd {

struct PairingOptions {
  int cameras = 2;
  // Frames whose capture times (FrameInfo::captureNs) differ by at most this
  // belong to one set (default: a quarter of the frame period, set by the caller).
  std::int64_t toleranceNs = 50'000'000;
  // A frame that has waited this long (in the capture clock, against the newest
  // frame of any camera) for its partners is dropped as unmatched. Infinite for
  // replay as fast as possible, where one camera may run ahead of another.
  std::int64_t maxWaitNs = std::numeric_limits<std::int64_t>::max();
};

// Where the pairer's decisions go.
class PairingOutput {
 public:
  virtual ~PairingOutput() = default;
  // A complete set, one frame per camera, in camera order (transfers the frames).
  virtual void onSet(const FrameSet& set) = 0;
  // A frame that cannot be part of any set (transfers the frame).
  virtual void onUnmatched(Frame* frame) = 0;
};

// Groups frames of N cameras into synchronised sets.
//
// Rule: frames of each camera arrive in capture order. When every camera has a
// frame waiting, the heads are compared: by trigger id when all heads carry
// one, else by capture time. Equal ids (or capture times within the tolerance)
// make a set, whose capture time is the reference camera's; otherwise every head older than the
// newest head (by id, or by more than the tolerance) can never find its partners — the partners
// would have to be older than frames already received — and is dropped as unmatched. So a set is
// never made of frames of different trigger instants, and each frame is either
// in exactly one set or counted unmatched exactly once.
//
// A camera that stops delivering holds the others' frames back until they have
// waited maxWaitNs or a camera's backlog exceeds kMaxPending; then the oldest is
// dropped as unmatched.
//
// Thread safety: one thread (the pairing stage) calls everything. Allocates
// nothing: each camera's backlog is a fixed ring.
class FramePairer {
 public:
  static constexpr std::size_t kMaxPending = 32;

  explicit FramePairer(const PairingOptions& options);

  void add(Frame* frame, PairingOutput& out);
  // Drops every frame still waiting (end of run) as unmatched.
  void flush(PairingOutput& out);

  std::uint64_t setsMade() const { return setsMade_; }
  std::uint64_t unmatched(int camera) const { return unmatched_[camera]; }
  std::size_t pending(int camera) const { return rings_[camera].size; }

 private:
  struct Ring {
    std::array<Frame*, kMaxPending> items{};
    std::size_t head = 0;
    std::size_t size = 0;
    Frame* front() const { return items[head]; }
    void pushBack(Frame* f) {
      items[(head + size) % kMaxPending] = f;
      ++size;
    }
    Frame* popFront() {
      Frame* f = items[head];
      head = (head + 1) % kMaxPending;
      --size;
      return f;
    }
  };

  void match(PairingOutput& out);
  void dropFront(int camera, PairingOutput& out);

  PairingOptions options_;
  std::array<Ring, kMaxCameras> rings_{};
  std::array<std::uint64_t, kMaxCameras> unmatched_{};
  std::uint64_t setsMade_ = 0;
  std::int64_t newestNs_ = std::numeric_limits<std::int64_t>::min();
};

}  // namespace alignd
