#pragma once

#include <array>
#include <string>
#include <string_view>
#include <vector>

#include "daemon/core/status.h"

namespace alignd {

// Real-time placement of alignd's threads: CPU affinity and SCHED_FIFO
// priority per thread role, and mlockall(). Applied when the process is
// permitted (RLIMIT_RTPRIO / CAP_SYS_NICE, RLIMIT_MEMLOCK / CAP_IPC_LOCK; see
// systemd/alignd.service) and otherwise left as it is; what was asked for and
// what took effect is kept for the health report.
enum class ThreadRole { kCapture = 0, kPairing, kAlign, kWriter };
inline constexpr int kThreadRoleCount = 4;
std::string_view threadRoleName(ThreadRole role);

struct ThreadRtPolicy {
  std::vector<int> cpus;  // empty: any CPU (unchanged)
  int priority = 0;       // 0: SCHED_OTHER (unchanged); 1..99: SCHED_FIFO at this priority
  bool wanted() const { return !cpus.empty() || priority > 0; }
};

struct RealtimePolicy {
  std::array<ThreadRtPolicy, kThreadRoleCount> threads;  // indexed by ThreadRole
  bool lockMemory = false;                               // mlockall(MCL_CURRENT | MCL_FUTURE)
  ThreadRtPolicy& of(ThreadRole r) { return threads[static_cast<int>(r)]; }
  const ThreadRtPolicy& of(ThreadRole r) const { return threads[static_cast<int>(r)]; }
  bool wanted() const;
};

// What applying a ThreadRtPolicy did on one thread.
struct ThreadRtResult {
  std::string role;
  std::vector<int> cpus;  // asked for
  int priority = 0;       // asked for
  bool affinityApplied = false;
  bool priorityApplied = false;
  std::string error;  // empty when everything asked for took effect
};

struct RealtimeReport {
  bool configured = false;  // a policy was installed (setRealtimePolicy)
  bool lockMemoryRequested = false;
  bool lockMemoryApplied = false;
  std::string lockMemoryError;
  std::vector<ThreadRtResult> threads;  // in the order the threads started
};

// Parses a CPU list of the form "0", "1-3", "0,2-3" (as taskset/systemd).
// Errors name `field` (when not empty).
Result<std::vector<int>> parseCpuList(std::string_view text, std::string_view field);
std::string formatCpuList(const std::vector<int>& cpus);

// Applies `policy` to the calling thread; never fails hard.
ThreadRtResult applyThreadPolicy(std::string_view role, const ThreadRtPolicy& policy);
// mlockall(MCL_CURRENT | MCL_FUTURE).
Status lockAllMemory();

// Process-wide policy: set once at start (run.cpp), before the threads start;
// each thread then calls applyRealtime(role) first thing. The results are
// collected for realtimeReport(). Thread-safe.
void setRealtimePolicy(const RealtimePolicy& policy);
void applyRealtime(ThreadRole role);
RealtimeReport realtimeReport();
// Forgets the policy and the results (tests, a new session).
void resetRealtime();

}  // namespace alignd
