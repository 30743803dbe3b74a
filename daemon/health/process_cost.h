#pragma once

#include <cstdint>
#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace alignd {

// One thread of the process: its name (/proc/.../task/<tid>/comm, as
// pthread_setname_np set it) and what it cost.
struct ThreadCost {
  int tid = 0;
  std::string name;
  double cpuS = 0.0;        // user + system CPU time since the thread started
  double cpuPercent = 0.0;  // over the window, of one core (100: one core busy)
};

// What the process costs: CPU and resident memory, for the health document.
struct ProcessCost {
  std::string error;        // not empty: /proc could not be read; the rest is unset
  double windowS = 0.0;     // the span the rates cover; 0: no earlier sample yet
  double cpuS = 0.0;        // user + system CPU time of the whole process
  double cpuPercent = 0.0;  // over the window, of one core (200: two cores busy)
  std::uint64_t rssBytes = 0;
  std::vector<ThreadCost> threads;  // by name, then tid
};

// {"cpu_percent":..,"cpu_s":..,"rss_bytes":..,"window_s":..,
//  "threads":[{"name":..,"tid":..,"cpu_percent":..,"cpu_s":..},...]}, or
// {"error":"..."}.
nlohmann::json toJson(const ProcessCost& cost);

// Measures the process's own cost from /proc: utime + stime and rss of
// <proc>/stat, and for each thread utime + stime of <proc>/task/<tid>/stat and
// its name from <proc>/task/<tid>/comm. Rates are CPU time over the time
// between two samples; a sample is taken only when the last one is at least
// minIntervalNs old (a sooner call returns the last result), so that rates
// span several clock ticks (CPU times advance by 1/CLK_TCK, 10 ms here).
//
// Nothing here is on the frame path: the health server samples when it is
// asked for its status. A thread that ended between two samples is left out;
// one that started counts its CPU time since it started.
//
// Not thread safe: one thread (the health server's) calls sample().
class ProcessCostMeter {
 public:
  explicit ProcessCostMeter(std::filesystem::path procDir = "/proc/self",
                            std::int64_t minIntervalNs = 1'000'000'000);

  // The cost at monotonic time nowNs (CLOCK_MONOTONIC), rates over the window
  // since the previous sample. The first call's rates are 0 with windowS 0.
  const ProcessCost& sample(std::int64_t nowNs);

 private:
  std::filesystem::path procDir_;
  std::int64_t minIntervalNs_;
  double secondsPerTick_;
  std::uint64_t pageBytes_;
  bool sampled_ = false;
  std::int64_t lastNs_ = 0;
  std::uint64_t lastTicks_ = 0;
  std::map<int, std::uint64_t> lastThreadTicks_;  // by tid
  ProcessCost last_;
};

}  // namespace alignd
