#pragma once

#include <atomic>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <vector>

#include <opencv2/core/mat.hpp>

#include "daemon/core/frame.h"

namespace alignd {

// A fixed set of image buffers of one size and type, allocated and pre-faulted
// (every page touched) at construction so that the frame path never allocates
// and never takes a first-touch page fault.
//
// Thread safety: tryAcquire() and release() are lock-free and may be called
// from any threads concurrently (each slot has an atomic owner flag; acquire
// scans for a free slot with a compare-exchange, release is one store). The
// pool must outlive every Frame* it handed out.
//
// Ownership: the pool owns the memory. A Frame* returned by tryAcquire() is
// borrowed by the caller until it passes it to release(), exactly once.
class FramePool {
 public:
  FramePool(std::size_t count, cv::Size size, int type);
  ~FramePool();
  FramePool(const FramePool&) = delete;
  FramePool& operator=(const FramePool&) = delete;

  // A free frame, its info reset, or nullptr when every frame is in use
  // (counted in exhausted()). Never blocks, never allocates.
  Frame* tryAcquire();
  // Returns a frame obtained from this pool.
  void release(Frame* frame);

  std::size_t capacity() const { return frames_.size(); }
  std::size_t inUse() const { return inUse_.load(std::memory_order_relaxed); }
  std::uint64_t exhausted() const { return exhausted_.load(std::memory_order_relaxed); }
  cv::Size size() const { return size_; }
  int type() const { return type_; }
  std::size_t bytesPerFrame() const { return frameBytes_; }

 private:
  cv::Size size_;
  int type_;
  std::size_t frameBytes_;
  std::size_t stride_;  // bytes between frames, a multiple of the page size
  std::unique_ptr<std::uint8_t, void (*)(void*)> memory_;
  std::vector<Frame> frames_;
  std::unique_ptr<std::atomic<bool>[]> busy_;
  std::atomic<std::size_t> next_{0};  // where the next scan starts (spreads slots)
  std::atomic<std::size_t> inUse_{0};
  std::atomic<std::uint64_t> exhausted_{0};
};

}  // namespace alignd
