// SoftwareTriggerGroup with in-process targets in place of cameras: each
// records the ids it was asked to send, and one can be made to block in its
// send the way a GigE camera that went away blocks its TriggerSoftware command
// until the GVCP timeout. (The real cameras are in
// tests/integration/aravis; here the group's threads alone, also under TSan.)
#include "drivers/aravis/software_trigger_group.h"

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <mutex>
#include <thread>
#include <vector>

#include <gtest/gtest.h>

namespace alignd {
namespace {

using namespace std::chrono_literals;

class RecordingTarget final : public SoftwareTriggerTarget {
 public:
  FireResult fireSoftwareTrigger(std::int64_t triggerId) override {
    std::unique_lock lock(mutex_);
    ids_.push_back(triggerId);
    changed_.notify_all();
    if (blockOn_ >= 0 && triggerId == blockOn_) {
      blocked_ = true;
      changed_.notify_all();
      changed_.wait(lock, [&] { return released_; });
      blocked_ = false;
      returned_ = true;
    }
    return FireResult::kSent;
  }
  void blockOn(std::int64_t id) {
    std::lock_guard lock(mutex_);
    blockOn_ = id;
  }
  void release() {
    std::lock_guard lock(mutex_);
    released_ = true;
    changed_.notify_all();
  }
  bool waitBlocked() {
    std::unique_lock lock(mutex_);
    return changed_.wait_for(lock, 30s, [&] { return blocked_; });
  }
  bool waitIds(std::size_t n) {
    std::unique_lock lock(mutex_);
    return changed_.wait_for(lock, 60s, [&] { return ids_.size() >= n; });
  }
  std::vector<std::int64_t> ids() const {
    std::lock_guard lock(mutex_);
    return ids_;
  }
  bool returned() const {
    std::lock_guard lock(mutex_);
    return returned_;
  }

 private:
  mutable std::mutex mutex_;
  std::condition_variable changed_;
  std::vector<std::int64_t> ids_;
  std::int64_t blockOn_ = -1;
  bool blocked_ = false;
  bool released_ = false;
  bool returned_ = false;
};

bool consecutive(const std::vector<std::int64_t>& ids) {
  for (std::size_t i = 1; i < ids.size(); ++i) {
    if (ids[i] != ids[i - 1] + 1) return false;
  }
  return true;
}

std::uint64_t counter(const SoftwareTriggerGroup& group, const std::string& key) {
  for (const auto& [k, v] : group.counters()) {
    if (k == key) return v;
  }
  ADD_FAILURE() << "no counter " << key;
  return 0;
}

TEST(SoftwareTriggerGroup, StartsWhenTheRigIsCompleteAndFiresEveryMemberWithEachId) {
  SoftwareTriggerGroup group(5.0);  // the payload's rate
  RecordingTarget a;
  RecordingTarget b;
  group.expect();
  group.expect();
  group.join(&a);
  EXPECT_FALSE(group.running());
  group.join(&b);
  EXPECT_TRUE(group.running());
  ASSERT_TRUE(a.waitIds(6));
  ASSERT_TRUE(b.waitIds(6));
  group.leave(&a);
  group.leave(&b);
  // Every firing went to every member, or past a member whose thread had not
  // yet taken the one before (counted as busy: on a loaded machine a sender
  // thread can miss its 200 ms). Nothing else: no id twice, none out of order,
  // none that was not fired, none lost without a count.
  const auto firings = static_cast<std::int64_t>(counter(group, "firings"));
  const auto busy = static_cast<std::int64_t>(counter(group, "member_busy"));
  for (const auto& ids : {a.ids(), b.ids()}) {
    ASSERT_FALSE(ids.empty());
    EXPECT_GE(ids.front(), 0);
    EXPECT_LT(ids.back(), firings);
    for (std::size_t i = 1; i < ids.size(); ++i) EXPECT_LT(ids[i - 1], ids[i]);
  }
  EXPECT_EQ(static_cast<std::int64_t>(a.ids().size() + b.ids().size()) + busy, 2 * firings);
  if (busy == 0) {
    EXPECT_EQ(a.ids().front(), 0);
    EXPECT_TRUE(consecutive(a.ids()));
    EXPECT_EQ(a.ids(), b.ids());
  }
}

TEST(SoftwareTriggerGroup, AMemberBlockedInItsSendHoldsUpOnlyItself) {
  SoftwareTriggerGroup group(5.0);
  RecordingTarget healthy;
  RecordingTarget gone;
  gone.blockOn(5);  // a camera unplugged after firing 4: its command hangs
  group.expect();
  group.expect();
  group.join(&healthy);
  group.join(&gone);
  ASSERT_TRUE(gone.waitBlocked());
  const std::size_t atBlock = healthy.ids().size();
  // The other camera is fired on: 10 more firings while the first one hangs.
  ASSERT_TRUE(healthy.waitIds(atBlock + 10));
  EXPECT_EQ(gone.ids().back(), 5);  // nothing more while it is stuck
  gone.release();
  ASSERT_TRUE(gone.waitIds(gone.ids().size() + 3));
  group.leave(&healthy);
  group.leave(&gone);
  // Each firing went to each member or past it (counted).
  const std::uint64_t firings = counter(group, "firings");
  const std::uint64_t busy = counter(group, "member_busy");
  EXPECT_EQ(busy, 2 * firings - healthy.ids().size() - gone.ids().size());
  // At least the firings after the stuck one that the other member got while
  // waiting (10, less the one or two it may not have had yet at the block).
  EXPECT_GE(busy, 8u);
  EXPECT_FALSE(consecutive(gone.ids()));
  // The healthy member was not held up: it may miss a firing now and then to
  // its own scheduling on a loaded machine, far fewer than the stuck one.
  EXPECT_GE(firings - gone.ids().size(), 8u);
  EXPECT_LE(4 * (firings - healthy.ids().size()), firings - gone.ids().size());
}

TEST(SoftwareTriggerGroup, LeaveWaitsForTheSendInProgress) {
  SoftwareTriggerGroup group(50.0);
  RecordingTarget target;
  target.blockOn(2);
  group.expect();
  group.join(&target);
  ASSERT_TRUE(target.waitBlocked());
  std::thread releaser([&] {
    std::this_thread::sleep_for(200ms);
    target.release();
  });
  group.leave(&target);  // must not return while the target is inside its send
  EXPECT_TRUE(target.returned());
  releaser.join();
  EXPECT_FALSE(group.running());
}

}  // namespace
}  // namespace alignd
