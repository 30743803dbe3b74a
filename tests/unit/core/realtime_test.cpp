// Real-time placement: CPU lists, affinity and SCHED_FIFO on a real thread
// (checked back through the kernel), and the process-wide report.
#include "daemon/core/realtime.h"

#include <gtest/gtest.h>
#include <pthread.h>
#include <sched.h>

#include <thread>

namespace alignd {
namespace {

TEST(CpuList, ParsesSinglesRangesAndLists) {
  auto a = parseCpuList("2", "f");
  ASSERT_TRUE(a) << a.message();
  EXPECT_EQ(a.value(), (std::vector<int>{2}));
  auto b = parseCpuList("0,2-4, 7", "f");
  ASSERT_TRUE(b) << b.message();
  EXPECT_EQ(b.value(), (std::vector<int>{0, 2, 3, 4, 7}));
  EXPECT_EQ(formatCpuList(b.value()), "0,2-4,7");
}

TEST(CpuList, RejectsBadListsNamingTheField) {
  for (const char* bad : {"", "x", "3-1", "1,", ",1", "1-", "-1", "99999"}) {
    auto r = parseCpuList(bad, "realtime.align.cpus");
    ASSERT_FALSE(r) << "'" << bad << "' accepted";
    EXPECT_NE(r.message().find("realtime.align.cpus"), std::string::npos) << r.message();
  }
}

// The first CPU this process may run on.
int firstAllowedCpu() {
  cpu_set_t set;
  CPU_ZERO(&set);
  EXPECT_EQ(sched_getaffinity(0, sizeof(set), &set), 0);
  for (int c = 0; c < CPU_SETSIZE; ++c)
    if (CPU_ISSET(c, &set)) return c;
  return -1;
}

TEST(ThreadPolicy, PinsTheCallingThreadAndReportsThePriorityOutcome) {
  const int cpu = firstAllowedCpu();
  ASSERT_GE(cpu, 0);
  ThreadRtResult r;
  int policyAfter = -1, prioAfter = -1, cpusAfter = -1;
  bool onlyCpu = false;
  std::thread t([&] {
    r = applyThreadPolicy("align", ThreadRtPolicy{{cpu}, 10});
    cpu_set_t set;
    CPU_ZERO(&set);
    pthread_getaffinity_np(pthread_self(), sizeof(set), &set);
    cpusAfter = CPU_COUNT(&set);
    onlyCpu = CPU_ISSET(cpu, &set);
    sched_param sp{};
    pthread_getschedparam(pthread_self(), &policyAfter, &sp);
    prioAfter = sp.sched_priority;
  });
  t.join();
  EXPECT_EQ(r.role, "align");
  EXPECT_TRUE(r.affinityApplied) << r.error;
  EXPECT_EQ(cpusAfter, 1);
  EXPECT_TRUE(onlyCpu);
  if (r.priorityApplied) {
    EXPECT_EQ(policyAfter, SCHED_FIFO);
    EXPECT_EQ(prioAfter, 10);
    EXPECT_TRUE(r.error.empty()) << r.error;
  } else {
    // Not permitted here (no RLIMIT_RTPRIO / CAP_SYS_NICE): left as it was.
    EXPECT_EQ(policyAfter, SCHED_OTHER);
    EXPECT_NE(r.error.find("SCHED_FIFO 10"), std::string::npos) << r.error;
  }
}

TEST(ThreadPolicy, AnUnusableCpuIsReportedNotFatal) {
  ThreadRtResult r;
  std::thread t([&] { r = applyThreadPolicy("writer", ThreadRtPolicy{{CPU_SETSIZE - 1}, 0}); });
  t.join();
  EXPECT_FALSE(r.affinityApplied);
  EXPECT_NE(r.error.find("affinity"), std::string::npos) << r.error;
}

TEST(RealtimeRegistry, AppliesPerRoleAndCollectsTheResults) {
  resetRealtime();
  applyRealtime(ThreadRole::kAlign);  // no policy installed: nothing recorded
  EXPECT_FALSE(realtimeReport().configured);
  EXPECT_TRUE(realtimeReport().threads.empty());

  RealtimePolicy p;
  p.of(ThreadRole::kWriter).cpus = {firstAllowedCpu()};
  setRealtimePolicy(p);
  std::thread a([] { applyRealtime(ThreadRole::kAlign); });  // nothing asked: not listed
  std::thread w([] { applyRealtime(ThreadRole::kWriter); });
  a.join();
  w.join();
  const RealtimeReport rep = realtimeReport();
  EXPECT_TRUE(rep.configured);
  EXPECT_FALSE(rep.lockMemoryRequested);
  ASSERT_EQ(rep.threads.size(), 1u);
  EXPECT_EQ(rep.threads[0].role, "writer");
  EXPECT_TRUE(rep.threads[0].affinityApplied) << rep.threads[0].error;
  resetRealtime();
  EXPECT_FALSE(realtimeReport().configured);
}

}  // namespace
}  // namespace alignd
