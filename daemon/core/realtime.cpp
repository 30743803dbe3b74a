#include "daemon/core/realtime.h"

#include <pthread.h>
#include <sched.h>
#include <sys/mman.h>

#include <algorithm>
#include <cerrno>
#include <charconv>
#include <cstring>
#include <mutex>
#include <set>

namespace alignd {

namespace {

std::string errnoText(int err) {
  return std::strerror(err);
}

struct Registry {
  std::mutex mutex;
  RealtimePolicy policy;
  RealtimeReport report;
};

Registry& registry() {
  static Registry r;
  return r;
}

bool parseInt(std::string_view s, int& out) {
  if (s.empty()) return false;
  const auto* end = s.data() + s.size();
  auto [p, ec] = std::from_chars(s.data(), end, out);
  return ec == std::errc() && p == end;
}

}  // namespace

std::string_view threadRoleName(ThreadRole role) {
  switch (role) {
    case ThreadRole::kCapture:
      return "capture";
    case ThreadRole::kPairing:
      return "pairing";
    case ThreadRole::kAlign:
      return "align";
    case ThreadRole::kWriter:
      return "writer";
  }
  return "unknown";
}

bool RealtimePolicy::wanted() const {
  return lockMemory ||
         std::any_of(threads.begin(), threads.end(), [](const auto& t) { return t.wanted(); });
}

Result<std::vector<int>> parseCpuList(std::string_view text, std::string_view field) {
  const auto bad = [&](const std::string& why) {
    const std::string prefix = field.empty() ? "" : "field '" + std::string(field) + "': ";
    return Status::error(prefix + why + " in CPU list '" + std::string(text) +
                         "' (expected e.g. 2, 1-3 or 0,2-3)");
  };
  std::set<int> cpus;
  std::string_view rest = text;
  while (!rest.empty()) {
    const auto comma = rest.find(',');
    std::string_view item = rest.substr(0, comma);
    rest = comma == std::string_view::npos ? std::string_view() : rest.substr(comma + 1);
    while (!item.empty() && item.front() == ' ') item.remove_prefix(1);
    while (!item.empty() && item.back() == ' ') item.remove_suffix(1);
    if (item.empty()) return bad("an empty entry");
    int lo = 0, hi = 0;
    const auto dash = item.find('-');
    if (dash == std::string_view::npos) {
      if (!parseInt(item, lo)) return bad("'" + std::string(item) + "' is not a CPU number");
      hi = lo;
    } else if (!parseInt(item.substr(0, dash), lo) || !parseInt(item.substr(dash + 1), hi)) {
      return bad("'" + std::string(item) + "' is not a range");
    }
    if (lo < 0 || hi < lo) return bad("'" + std::string(item) + "' is not an ascending range");
    if (hi >= CPU_SETSIZE) return bad("CPU " + std::to_string(hi) + " is out of range");
    for (int c = lo; c <= hi; ++c) cpus.insert(c);
    if (comma != std::string_view::npos && rest.empty()) return bad("a trailing comma");
  }
  if (cpus.empty()) return bad("no CPU");
  return std::vector<int>(cpus.begin(), cpus.end());
}

std::string formatCpuList(const std::vector<int>& cpus) {
  std::string out;
  for (std::size_t i = 0; i < cpus.size();) {
    std::size_t j = i;
    while (j + 1 < cpus.size() && cpus[j + 1] == cpus[j] + 1) ++j;
    if (!out.empty()) out += ',';
    out += std::to_string(cpus[i]);
    if (j > i) out += '-' + std::to_string(cpus[j]);
    i = j + 1;
  }
  return out;
}

ThreadRtResult applyThreadPolicy(std::string_view role, const ThreadRtPolicy& policy) {
  ThreadRtResult r;
  r.role = std::string(role);
  r.cpus = policy.cpus;
  r.priority = policy.priority;
  std::string errors;
  if (!policy.cpus.empty()) {
    cpu_set_t set;
    CPU_ZERO(&set);
    for (int c : policy.cpus) CPU_SET(c, &set);
    const int rc = pthread_setaffinity_np(pthread_self(), sizeof(set), &set);
    if (rc == 0) {
      r.affinityApplied = true;
    } else {
      errors += "affinity " + formatCpuList(policy.cpus) + ": " + errnoText(rc);
    }
  }
  if (policy.priority > 0) {
    sched_param sp{};
    sp.sched_priority = policy.priority;
    const int rc = pthread_setschedparam(pthread_self(), SCHED_FIFO, &sp);
    if (rc == 0) {
      r.priorityApplied = true;
    } else {
      if (!errors.empty()) errors += "; ";
      errors += "SCHED_FIFO " + std::to_string(policy.priority) + ": " + errnoText(rc);
      if (rc == EPERM) errors += " (needs LimitRTPRIO or CAP_SYS_NICE)";
    }
  }
  r.error = std::move(errors);
  return r;
}

Status lockAllMemory() {
  if (mlockall(MCL_CURRENT | MCL_FUTURE) != 0) {
    const int err = errno;
    std::string msg = "mlockall: " + errnoText(err);
    if (err == ENOMEM || err == EPERM) msg += " (needs LimitMEMLOCK=infinity or CAP_IPC_LOCK)";
    return Status::error(msg);
  }
  return Status::ok();
}

void setRealtimePolicy(const RealtimePolicy& policy) {
  auto& reg = registry();
  std::lock_guard lock(reg.mutex);
  reg.policy = policy;
  reg.report = RealtimeReport{};
  reg.report.configured = true;
  reg.report.lockMemoryRequested = policy.lockMemory;
  if (policy.lockMemory) {
    const Status s = lockAllMemory();
    reg.report.lockMemoryApplied = s.isOk();
    reg.report.lockMemoryError = s.message();
  }
}

void applyRealtime(ThreadRole role) {
  auto& reg = registry();
  ThreadRtPolicy policy;
  {
    std::lock_guard lock(reg.mutex);
    if (!reg.report.configured) return;
    policy = reg.policy.of(role);
  }
  if (!policy.wanted()) return;
  ThreadRtResult r = applyThreadPolicy(threadRoleName(role), policy);
  std::lock_guard lock(reg.mutex);
  reg.report.threads.push_back(std::move(r));
}

RealtimeReport realtimeReport() {
  auto& reg = registry();
  std::lock_guard lock(reg.mutex);
  return reg.report;
}

void resetRealtime() {
  auto& reg = registry();
  std::lock_guard lock(reg.mutex);
  if (reg.report.lockMemoryApplied) munlockall();
  reg.policy = RealtimePolicy{};
  reg.report = RealtimeReport{};
}

}  // namespace alignd
