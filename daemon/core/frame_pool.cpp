#include "daemon/core/frame_pool.h"

#include <unistd.h>

#include <cstdlib>
#include <cstring>
#include <new>
#include <stdexcept>

namespace alignd {

namespace {

std::uint8_t* allocatePages(std::size_t bytes) {
  void* p = nullptr;
  const auto page = static_cast<std::size_t>(sysconf(_SC_PAGESIZE));
  if (posix_memalign(&p, page, bytes) != 0) throw std::bad_alloc();
  // Touch every page now: the frame path must not pay first-touch faults.
  std::memset(p, 0, bytes);
  return static_cast<std::uint8_t*>(p);
}

}  // namespace

FramePool::FramePool(std::size_t count, cv::Size size, int type)
    : size_(size),
      type_(type),
      frameBytes_(static_cast<std::size_t>(size.area()) * CV_ELEM_SIZE(type)),
      stride_(0),
      memory_(nullptr, &std::free) {
  if (count == 0 || size.width <= 0 || size.height <= 0) {
    throw std::invalid_argument("FramePool needs at least one frame of a positive size");
  }
  const auto page = static_cast<std::size_t>(sysconf(_SC_PAGESIZE));
  stride_ = (frameBytes_ + page - 1) / page * page;
  memory_.reset(allocatePages(stride_ * count));
  frames_.resize(count);
  busy_ = std::make_unique<std::atomic<bool>[]>(count);
  for (std::size_t i = 0; i < count; ++i) {
    frames_[i].image = cv::Mat(size, type, memory_.get() + i * stride_);
    busy_[i].store(false, std::memory_order_relaxed);
  }
}

FramePool::~FramePool() = default;

Frame* FramePool::tryAcquire() {
  const std::size_t n = frames_.size();
  const std::size_t start = next_.load(std::memory_order_relaxed);
  for (std::size_t k = 0; k < n; ++k) {
    const std::size_t i = (start + k) % n;
    bool expected = false;
    if (!busy_[i].load(std::memory_order_relaxed) &&
        busy_[i].compare_exchange_strong(expected, true, std::memory_order_acquire,
                                         std::memory_order_relaxed)) {
      next_.store((i + 1) % n, std::memory_order_relaxed);
      inUse_.fetch_add(1, std::memory_order_relaxed);
      frames_[i].info = FrameInfo{};
      return &frames_[i];
    }
  }
  exhausted_.fetch_add(1, std::memory_order_relaxed);
  return nullptr;
}

void FramePool::release(Frame* frame) {
  const auto i = static_cast<std::size_t>(frame - frames_.data());
  inUse_.fetch_sub(1, std::memory_order_relaxed);
  // Release: whatever the last owner wrote into the frame is visible to the next.
  busy_[i].store(false, std::memory_order_release);
}

}  // namespace alignd
