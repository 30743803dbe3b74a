#pragma once

#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <memory>
#include <mutex>
#include <thread>
#include <vector>

#include "daemon/core/status.h"
#include "daemon/pipeline/frame_source.h"

namespace alignd {

// One camera of a software-triggered rig, as the trigger group sees it.
// Implemented by AravisSource; the group calls it from its own thread.
class SoftwareTriggerTarget {
 public:
  enum class FireResult { kSent, kSkipped, kFailed };
  virtual ~SoftwareTriggerTarget() = default;
  // Sends one software trigger numbered `triggerId` to the camera if it is
  // connected and streaming (kSent), else does nothing (kSkipped); kFailed when
  // the device did not acknowledge the command. May block for the device's
  // command timeout (GVCP: about 2.5 s) when the camera has gone away.
  virtual FireResult fireSoftwareTrigger(std::int64_t triggerId) = 0;
};

// Fires the software trigger of every camera of a rig together, at a fixed
// rate, and numbers each firing with a trigger id (0, 1, 2, ...) so that the
// frames the cameras return can be paired by id rather than by time.
//
// Each period the group's thread wakes at an absolute CLOCK_MONOTONIC
// deadline (std::condition_variable::wait_until on steady_clock, which
// libstdc++ implements with pthread_cond_clockwait(CLOCK_MONOTONIC)), so the
// rate does not drift with the time spent triggering, and hands the firing's
// id to every member's own sender thread, which sends the command. The
// members' commands go out side by side, and a camera that no longer answers
// (its command blocks until the GVCP timeout, about 2.5 s) holds up only its
// own sender: the rest of the rig is fired on time. A member still sending an
// earlier firing when the next one comes does not get it (counted in
// "member_busy"); its frame for that id does not exist, and the other
// cameras' frames of that id go unmatched. When the group's own thread falls
// behind by whole periods they are skipped, not made up, and counted in
// "overruns"; trigger ids stay consecutive per firing.
//
// A rig's group is complete when every camera expected of it (expect(), once
// per camera when the config is read) has joined: join() then starts the
// firing, so that the first trigger id reaches every camera. The first
// leave() stops it (the rig is stopping; firing the rest only makes frames
// without partners). A camera that is lost stays a member: it skips its
// firings until it is back.
//
// Thread safety: start/stop/join/leave/expect from the control thread(s)
// (sources join in start() and leave in stop()); they are serialised by a
// mutex of their own. leave() waits for the member's send in progress to
// finish, so a target may be destroyed once leave() returned. counters() from
// any thread.
//
// Ownership: members are borrowed; the group must outlive its members' time
// in it (AravisSource holds it by shared_ptr). The group owns its thread and
// joins it in stop() / the destructor, and one sender thread per member,
// joined in leave() / the destructor.
class SoftwareTriggerGroup {
 public:
  explicit SoftwareTriggerGroup(double rateHz);
  ~SoftwareTriggerGroup();
  SoftwareTriggerGroup(const SoftwareTriggerGroup&) = delete;
  SoftwareTriggerGroup& operator=(const SoftwareTriggerGroup&) = delete;

  // Starts firing now (whoever has joined). Errors: a rate that is not
  // positive, or already running.
  Status start();
  // Stops firing and joins the thread. Does nothing when not running.
  void stop();

  // One more camera belongs to the rig (called when it is configured).
  void expect();
  // Adds a member; starts the firing once every expected member has joined.
  void join(SoftwareTriggerTarget* target);
  // Removes a member and stops the firing.
  void leave(SoftwareTriggerTarget* target);
  bool running() const { return running_.load(std::memory_order_acquire); }

  double rateHz() const { return rateHz_; }
  std::int64_t periodNs() const { return periodNs_; }
  // "firings", "overruns", "sends", "skips" (member not streaming),
  // "send_failures", "member_busy" (member still sending the firing before).
  SourceCounters counters() const;

 private:
  // One member and its sender thread. pending/busy/stop under mutex.
  struct Member {
    SoftwareTriggerTarget* target = nullptr;
    std::mutex mutex;
    std::condition_variable wake;
    std::int64_t pending = -1;  // the id to send next, -1: none
    bool busy = false;          // a send in progress
    bool stop = false;
    std::thread thread;
  };

  void run();
  void send(Member& member);
  static void stopMember(Member& member);
  Status startLocked();
  void stopLocked();

  const double rateHz_;
  const std::int64_t periodNs_;

  std::mutex controlMutex_;  // serialises start/stop/join/leave/expect
  int expected_ = 0;         // under controlMutex_

  std::mutex membersMutex_;  // held by the thread while it hands out one firing
  std::vector<std::unique_ptr<Member>> members_;
  std::atomic<bool> running_{false};

  std::mutex stateMutex_;
  std::condition_variable wake_;
  bool stopRequested_ = false;
  std::thread thread_;

  std::atomic<std::int64_t> nextTriggerId_{0};
  std::atomic<std::uint64_t> firings_{0};
  std::atomic<std::uint64_t> overruns_{0};
  std::atomic<std::uint64_t> sends_{0};
  std::atomic<std::uint64_t> skips_{0};
  std::atomic<std::uint64_t> sendFailures_{0};
  std::atomic<std::uint64_t> memberBusy_{0};
};

}  // namespace alignd
