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
  for (auto& member : members_) stopMember(*member);
}

void SoftwareTriggerGroup::stopMember(Member& member) {
  {
    std::lock_guard lock(member.mutex);
    member.stop = true;
  }
  member.wake.notify_all();
  if (member.thread.joinable()) member.thread.join();  // after the send in progress
}

void SoftwareTriggerGroup::send(Member& member) {
  std::unique_lock lock(member.mutex);
  for (;;) {
    member.wake.wait(lock, [&] { return member.stop || member.pending >= 0; });
    // A firing handed out before the stop is still sent: every camera of the
    // rig then ends on the same trigger id.
    if (member.pending < 0) return;
    const std::int64_t id = member.pending;
    member.pending = -1;
    member.busy = true;
    lock.unlock();
    switch (member.target->fireSoftwareTrigger(id)) {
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
    lock.lock();
    member.busy = false;
  }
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
    const bool known = std::any_of(members_.begin(), members_.end(),
                                   [&](const auto& m) { return m->target == target; });
    if (!known) {
      auto member = std::make_unique<Member>();
      member->target = target;
      Member* raw = member.get();
      member->thread = std::thread([this, raw] { send(*raw); });
      pthread_setname_np(member->thread.native_handle(), "alignd-swtrig-tx");
      members_.push_back(std::move(member));
    }
    members = members_.size();
  }
  if (expected_ > 0 && members >= static_cast<std::size_t>(expected_) && !thread_.joinable()) {
    (void)startLocked();  // the rate was checked when the group was made
  }
}

void SoftwareTriggerGroup::leave(SoftwareTriggerTarget* target) {
  std::lock_guard control(controlMutex_);
  stopLocked();  // no firing handed out after this
  std::unique_ptr<Member> gone;
  {
    std::lock_guard lock(membersMutex_);
    auto it = std::find_if(members_.begin(), members_.end(),
                           [&](const auto& m) { return m->target == target; });
    if (it == members_.end()) return;
    gone = std::move(*it);
    members_.erase(it);
  }
  stopMember(*gone);  // waits for its send in progress
}

SourceCounters SoftwareTriggerGroup::counters() const {
  return {
      {"firings", firings_.load(std::memory_order_relaxed)},
      {"overruns", overruns_.load(std::memory_order_relaxed)},
      {"sends", sends_.load(std::memory_order_relaxed)},
      {"skips", skips_.load(std::memory_order_relaxed)},
      {"send_failures", sendFailures_.load(std::memory_order_relaxed)},
      {"member_busy", memberBusy_.load(std::memory_order_relaxed)},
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
      for (auto& member : members_) {
        {
          std::lock_guard lock(member->mutex);
          if (member->busy || member->pending >= 0) {
            memberBusy_.fetch_add(1, std::memory_order_relaxed);
            continue;
          }
          member->pending = id;
        }
        member->wake.notify_one();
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
