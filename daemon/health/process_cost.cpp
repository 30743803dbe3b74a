#include "daemon/health/process_cost.h"

#include <unistd.h>

#include <algorithm>
#include <charconv>
#include <fstream>
#include <optional>
#include <sstream>
#include <system_error>

namespace alignd {

namespace {

struct StatFields {
  std::uint64_t ticks = 0;     // utime + stime
  std::uint64_t rssPages = 0;  // rss
};

std::optional<std::string> readSmallFile(const std::filesystem::path& path) {
  std::ifstream in(path);
  if (!in) return std::nullopt;
  std::ostringstream text;
  text << in.rdbuf();
  return text.str();
}

// /proc/<pid>/stat: "pid (comm) state ppid ...". The name may hold spaces and
// parentheses, so the fields are counted from the last ')': utime and stime
// are fields 14 and 15, rss field 24 (proc(5)). False when the line has not
// got them.
bool parseStat(const std::string& text, StatFields& out) {
  const std::size_t close = text.rfind(')');
  if (close == std::string::npos) return false;
  std::istringstream fields(text.substr(close + 1));
  std::string field;
  std::uint64_t utime = 0;
  for (int n = 3; n <= 24 && (fields >> field); ++n) {
    if (n != 14 && n != 15 && n != 24) continue;
    std::uint64_t value = 0;
    const auto [end, ec] = std::from_chars(field.data(), field.data() + field.size(), value);
    if (ec != std::errc() || end != field.data() + field.size()) return false;
    if (n == 14) utime = value;
    if (n == 15) out.ticks = utime + value;
    if (n == 24) {
      out.rssPages = value;
      return true;
    }
  }
  return false;
}

double percentOf(std::uint64_t ticks, double secondsPerTick, double windowS) {
  return windowS > 0.0 ? 100.0 * static_cast<double>(ticks) * secondsPerTick / windowS : 0.0;
}

}  // namespace

nlohmann::json toJson(const ProcessCost& cost) {
  if (!cost.error.empty()) return nlohmann::json{{"error", cost.error}};
  nlohmann::json threads = nlohmann::json::array();
  for (const ThreadCost& t : cost.threads) {
    threads.push_back(
        {{"name", t.name}, {"tid", t.tid}, {"cpu_percent", t.cpuPercent}, {"cpu_s", t.cpuS}});
  }
  return nlohmann::json{{"cpu_percent", cost.cpuPercent},
                        {"cpu_s", cost.cpuS},
                        {"rss_bytes", cost.rssBytes},
                        {"window_s", cost.windowS},
                        {"threads", std::move(threads)}};
}

ProcessCostMeter::ProcessCostMeter(std::filesystem::path procDir, std::int64_t minIntervalNs)
    : procDir_(std::move(procDir)),
      minIntervalNs_(minIntervalNs),
      secondsPerTick_(1.0 / static_cast<double>(std::max(1L, sysconf(_SC_CLK_TCK)))),
      pageBytes_(static_cast<std::uint64_t>(std::max(1L, sysconf(_SC_PAGESIZE)))) {}

const ProcessCost& ProcessCostMeter::sample(std::int64_t nowNs) {
  if (sampled_ && last_.error.empty() && nowNs - lastNs_ < minIntervalNs_) return last_;

  ProcessCost cost;
  const std::filesystem::path statPath = procDir_ / "stat";
  const std::optional<std::string> statText = readSmallFile(statPath);
  StatFields process;
  if (!statText || !parseStat(*statText, process)) {
    cost.error = statPath.string() + (statText ? ": not a stat line" : ": cannot be read");
    last_ = std::move(cost);
    return last_;
  }
  const double windowS = sampled_ ? static_cast<double>(nowNs - lastNs_) * 1e-9 : 0.0;
  cost.windowS = windowS;
  cost.cpuS = static_cast<double>(process.ticks) * secondsPerTick_;
  cost.rssBytes = process.rssPages * pageBytes_;
  cost.cpuPercent = sampled_ && process.ticks >= lastTicks_
                        ? percentOf(process.ticks - lastTicks_, secondsPerTick_, windowS)
                        : 0.0;

  std::map<int, std::uint64_t> threadTicks;
  std::error_code ec;
  for (const auto& entry : std::filesystem::directory_iterator(procDir_ / "task", ec)) {
    int tid = 0;
    const std::string name = entry.path().filename().string();
    const auto [end, parsed] = std::from_chars(name.data(), name.data() + name.size(), tid);
    if (parsed != std::errc() || end != name.data() + name.size()) continue;
    // A thread that ends while it is read is left out.
    const std::optional<std::string> text = readSmallFile(entry.path() / "stat");
    StatFields fields;
    if (!text || !parseStat(*text, fields)) continue;
    std::optional<std::string> comm = readSmallFile(entry.path() / "comm");
    if (!comm) continue;
    if (!comm->empty() && comm->back() == '\n') comm->pop_back();
    ThreadCost t;
    t.tid = tid;
    t.name = std::move(*comm);
    t.cpuS = static_cast<double>(fields.ticks) * secondsPerTick_;
    if (sampled_) {
      const auto before = lastThreadTicks_.find(tid);
      const std::uint64_t from = before == lastThreadTicks_.end() ? 0 : before->second;
      if (fields.ticks >= from) {
        t.cpuPercent = percentOf(fields.ticks - from, secondsPerTick_, windowS);
      }
    }
    threadTicks[tid] = fields.ticks;
    cost.threads.push_back(std::move(t));
  }
  std::sort(cost.threads.begin(), cost.threads.end(), [](const ThreadCost& a, const ThreadCost& b) {
    return a.name != b.name ? a.name < b.name : a.tid < b.tid;
  });

  sampled_ = true;
  lastNs_ = nowNs;
  lastTicks_ = process.ticks;
  lastThreadTicks_ = std::move(threadTicks);
  last_ = std::move(cost);
  return last_;
}

}  // namespace alignd
