#include "drivers/aravis/software_trigger_group.h"

#include <algorithm>
#include <chrono>
#include <cmath>

#include <pthread.h>

namespace alignd {

namespace {

std::int64_t periodFromRate(double rateHz) {
  if (!(rateHz > 0.0) || !std::isfinite(rateHz)) return 0;
  return static_cast<std::int64_t>(std::llround(1e9 / rateHz));
}

}  // namespace

SoftwareTriggerGroup::SoftwareTriggerGroup(double rateHz)
    : rateHz_(rateHz), periodNs_(periodFromRate(rateHz)) {}

SoftwareTriggerGroup::~SoftwareTriggerGroup() {
  stop();
}

Status SoftwareTriggerGroup::start() {
  std::lock_guard control(controlMutex_);
  return startLocked();
}

Status SoftwareTriggerGroup::startLocked() {
  if (periodNs_ <= 0) {
    return Status::error("software trigger: rate must be a positive number of Hz, not " +
                         std::to_string(rateHz_));
  }
  if (thread_.joinable()) return Status::error("software trigger: already running");
  {
    std::lock_guard lock(stateMutex_);
    stopRequested_ = false;
  }
  thread_ = std::thread([this] { run(); });
  pthread_setname_np(thread_.native_handle(), "alignd-swtrig");
  running_.store(true, std::memory_order_release);
  return Status::ok();
}

void SoftwareTriggerGroup::stop() {
  std::lock_guard control(controlMutex_);
  stopLocked();
}

void SoftwareTriggerGroup::stopLocked() {
  if (!thread_.joinable()) return;
  {
    std::lock_guard lock(stateMutex_);
    stopRequested_ = true;
  }
  wake_.notify_all();
  thread_.join();
  running_.store(false, std::memory_order_release);
}

void SoftwareTriggerGroup::expect() {
  std::lock_guard control(controlMutex_);
  ++expected_;
}

void SoftwareTriggerGroup::join(SoftwareTriggerTarget* target) {
  std::lock_guard control(controlMutex_);
  std::size_t members = 0;
  {
    std::lock_guard lock(membersMutex_);
    if (std::find(members_.begin(), members_.end(), target) == members_.end()) {
      members_.push_back(target);
    }
    members = members_.size();
  }
  if (expected_ > 0 && members >= static_cast<std::size_t>(expected_) && !thread_.joinable()) {
    (void)startLocked();  // the rate was checked when the group was made
  }
}

void SoftwareTriggerGroup::leave(SoftwareTriggerTarget* target) {
  std::lock_guard control(controlMutex_);
  stopLocked();  // outside membersMutex_: the thread holds it while firing
  std::lock_guard lock(membersMutex_);
  members_.erase(std::remove(members_.begin(), members_.end(), target), members_.end());
}

SourceCounters SoftwareTriggerGroup::counters() const {
  return {
      {"firings", firings_.load(std::memory_order_relaxed)},
      {"overruns", overruns_.load(std::memory_order_relaxed)},
      {"sends", sends_.load(std::memory_order_relaxed)},
      {"skips", skips_.load(std::memory_order_relaxed)},
      {"send_failures", sendFailures_.load(std::memory_order_relaxed)},
  };
}

void SoftwareTriggerGroup::run() {
  using Clock = std::chrono::steady_clock;  // CLOCK_MONOTONIC
  const auto period = std::chrono::nanoseconds(periodNs_);
  auto deadline = Clock::now() + period;
  std::unique_lock stateLock(stateMutex_);
  while (!stopRequested_) {
    if (wake_.wait_until(stateLock, deadline, [this] { return stopRequested_; })) break;
    stateLock.unlock();
    {
      std::lock_guard membersLock(membersMutex_);
      const std::int64_t id = nextTriggerId_.fetch_add(1, std::memory_order_relaxed);
      for (SoftwareTriggerTarget* member : members_) {
        switch (member->fireSoftwareTrigger(id)) {
          case SoftwareTriggerTarget::FireResult::kSent:
            sends_.fetch_add(1, std::memory_order_relaxed);
            break;
          case SoftwareTriggerTarget::FireResult::kSkipped:
            skips_.fetch_add(1, std::memory_order_relaxed);
            break;
          case SoftwareTriggerTarget::FireResult::kFailed:
            sendFailures_.fetch_add(1, std::memory_order_relaxed);
            break;
        }
      }
      firings_.fetch_add(1, std::memory_order_relaxed);
    }
    deadline += period;
    const auto now = Clock::now();
    if (now >= deadline) {
      // Fell behind by whole periods: skip them, keep the phase.
      const auto missed = (now - deadline) / period + 1;
      overruns_.fetch_add(static_cast<std::uint64_t>(missed), std::memory_order_relaxed);
      deadline += missed * period;
    }
    stateLock.lock();
  }
}

}  // namespace alignd
