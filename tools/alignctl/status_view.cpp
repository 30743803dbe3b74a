#include "tools/alignctl/status_view.h"

#include <cmath>
#include <cstdio>
#include <optional>
#include <sstream>
#include <string_view>

namespace alignd::ctl {

namespace {

using nlohmann::json;

const json* member(const json& obj, const char* key) {
  if (!obj.is_object()) return nullptr;
  auto it = obj.find(key);
  return it == obj.end() ? nullptr : &*it;
}

std::optional<double> number(const json& obj, const char* key) {
  const json* v = member(obj, key);
  if (v == nullptr || !v->is_number()) return std::nullopt;
  return v->get<double>();
}

std::optional<std::string> text(const json& obj, const char* key) {
  const json* v = member(obj, key);
  if (v == nullptr || !v->is_string()) return std::nullopt;
  return v->get<std::string>();
}

std::optional<bool> flag(const json& obj, const char* key) {
  const json* v = member(obj, key);
  if (v == nullptr || !v->is_boolean()) return std::nullopt;
  return v->get<bool>();
}

std::string fixed(double value, int decimals) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*f", decimals, value);
  return buf;
}

// Integers without decimals, others with `decimals`.
std::string num(double value, int decimals = 1) {
  if (std::isfinite(value) && value == std::floor(value) && std::fabs(value) < 1e15) {
    return fixed(value, 0);
  }
  return fixed(value, decimals);
}

std::string pad(std::string s, std::size_t width) {
  if (s.size() < width) s.append(width - s.size(), ' ');
  return s;
}

// "key value" pairs of the numeric members present, in the order given.
std::string numbers(const json& obj,
                    std::initializer_list<std::pair<const char*, std::string_view>> fields,
                    std::string_view unit = "") {
  std::string out;
  for (const auto& [key, label] : fields) {
    if (auto v = number(obj, key)) {
      if (!out.empty()) out += "  ";
      out += std::string(label) + " " + num(*v) + std::string(unit);
    }
  }
  return out;
}

std::string percentiles(const json& obj) {
  return numbers(obj, {{"p50", "p50"}, {"p99", "p99"}}, " ms");
}

void cameras(std::ostringstream& out, const json& list) {
  if (!list.is_array() || list.empty()) return;
  out << "cameras:\n";
  out << "  " << pad("#", 3) << pad("source", 28) << pad("link", 6) << pad("frames", 10)
      << pad("rate", 10) << pad("last", 10) << "dropped\n";
  std::size_t position = 0;
  for (const json& cam : list) {
    const auto index = number(cam, "index");
    std::string source = text(cam, "source").value_or("-");
    if (source.size() > 26) source = "..." + source.substr(source.size() - 23);
    const auto connected = flag(cam, "connected");
    const auto frames = number(cam, "frames");
    const auto rate = number(cam, "rate_hz");
    const auto age = number(cam, "last_frame_age_s");
    std::string dropped;
    if (const json* d = member(cam, "dropped"); d != nullptr && d->is_object()) {
      // Every reason the daemon reports, including ones newer than this tool.
      for (const auto& [reason, count] : d->items()) {
        if (!count.is_number()) continue;
        if (!dropped.empty()) dropped += " ";
        dropped += reason + "=" + num(count.get<double>());
      }
    } else if (auto n = number(cam, "dropped")) {
      dropped = num(*n);
    }
    out << "  " << pad(index ? num(*index) : std::to_string(position), 3) << pad(source, 28)
        << pad(connected ? (*connected ? "up" : "DOWN") : "-", 6)
        << pad(frames ? num(*frames) : "-", 10) << pad(rate ? fixed(*rate, 2) + " Hz" : "-", 10)
        << pad(age ? fixed(*age, 2) + " s" : "-", 10) << (dropped.empty() ? "-" : dropped) << "\n";
    ++position;
  }
}

void queues(std::ostringstream& out, const json& list) {
  if (!list.is_array() || list.empty()) return;
  out << "queues:\n";
  for (const json& q : list) {
    const auto depth = number(q, "depth");
    const auto capacity = number(q, "capacity");
    std::string fill = depth ? num(*depth) : "-";
    if (capacity) fill += "/" + num(*capacity);
    out << "  " << pad(text(q, "name").value_or("?"), 22) << pad("depth " + fill, 14)
        << numbers(q, {{"high_water", "high"}, {"dropped", "dropped"}}) << "\n";
  }
}

// The process's own cost: CPU and memory, then each thread by name.
void process(std::ostringstream& out, const json& p) {
  if (!p.is_object()) return;
  if (auto error = text(p, "error")) {
    out << "process:   ! " << *error << "\n";
    return;
  }
  std::string s;
  auto add = [&s](const std::string& part) { s += (s.empty() ? "" : "  ") + part; };
  if (auto cpu = number(p, "cpu_percent")) {
    std::string part = "cpu " + fixed(*cpu, 1) + " %";
    if (auto window = number(p, "window_s")) part += " over " + fixed(*window, 1) + " s";
    add(part);
  }
  if (auto t = number(p, "cpu_s")) add("cpu time " + fixed(*t, 1) + " s");
  if (auto rss = number(p, "rss_bytes")) add("rss " + formatBytes(*rss));
  if (!s.empty()) out << "process:   " << s << "\n";
  const json* threads = member(p, "threads");
  if (threads == nullptr || !threads->is_array()) return;
  for (const json& t : *threads) {
    const auto tid = number(t, "tid");
    const auto cpu = number(t, "cpu_percent");
    const auto time = number(t, "cpu_s");
    out << "  " << pad(text(t, "name").value_or("?"), 18) << pad(tid ? num(*tid) : "-", 9)
        << pad(cpu ? fixed(*cpu, 1) + " %" : "-", 10) << (time ? fixed(*time, 2) + " s" : "-")
        << "\n";
  }
}

}  // namespace

std::string formatBytes(double bytes) {
  static constexpr const char* kUnits[] = {"B", "KiB", "MiB", "GiB", "TiB"};
  std::size_t unit = 0;
  while (std::fabs(bytes) >= 1024.0 && unit + 1 < std::size(kUnits)) {
    bytes /= 1024.0;
    ++unit;
  }
  return (unit == 0 ? num(bytes, 0) : fixed(bytes, 1)) + " " + kUnits[unit];
}

std::string formatDuration(double seconds) {
  if (!std::isfinite(seconds) || seconds < 0) return "-";
  if (seconds < 60) return fixed(seconds, 1) + " s";
  const auto total = static_cast<long long>(seconds);
  const long long h = total / 3600, m = (total / 60) % 60, s = total % 60;
  char buf[64];
  if (h > 0) {
    std::snprintf(buf, sizeof buf, "%lldh %02lldm %02llds", h, m, s);
  } else {
    std::snprintf(buf, sizeof buf, "%lldm %02llds", m, s);
  }
  return buf;
}

std::string formatStatus(const json& status) {
  std::ostringstream out;
  if (!status.is_object()) {
    out << "unexpected status document: " << status.dump() << "\n";
    return out.str();
  }
  out << "alignd: " << text(status, "state").value_or("?");
  if (auto up = number(status, "uptime_s")) out << "   up " << formatDuration(*up);
  out << "\n";
  if (const json* reasons = member(status, "reasons"); reasons != nullptr && reasons->is_array()) {
    for (const json& r : *reasons) {
      out << "  ! " << (r.is_string() ? r.get<std::string>() : r.dump()) << "\n";
    }
  }
  if (const json* c = member(status, "cameras")) cameras(out, *c);
  if (const json* p = member(status, "pairs")) {
    const std::string s = numbers(*p, {{"made", "made"}, {"unmatched", "unmatched"}});
    if (!s.empty()) out << "pairs:     " << s << "\n";
  }
  if (const json* q = member(status, "queues")) queues(out, *q);
  if (const json* a = member(status, "align_ms")) {
    const std::string s = percentiles(*a);
    if (!s.empty()) out << "align:     " << s << "\n";
  }
  if (const json* l = member(status, "latency_ms")) {
    const std::string s = percentiles(*l);
    if (!s.empty()) out << "latency:   " << s << "\n";
  }
  if (const json* d = member(status, "disparity"); d != nullptr && d->is_object()) {
    std::string s;
    if (auto px = number(*d, "px")) s = fixed(*px, 2) + " px";
    std::string from = text(*d, "source").value_or("");
    if (auto alt = number(*d, "altitude_m")) {
      from += (from.empty() ? "" : " ") + fixed(*alt, 1) + " m";
    }
    if (!from.empty()) s += (s.empty() ? "" : " ") + ("(" + from + ")");
    if (!s.empty()) out << "disparity: " << s << "\n";
  }
  if (const json* st = member(status, "storage"); st != nullptr && st->is_object()) {
    if (auto session = text(*st, "session")) out << "storage:   " << *session << "\n";
    std::string s;
    auto add = [&s](const std::string& part) { s += (s.empty() ? "" : "  ") + part; };
    if (auto n = number(*st, "sets_written")) add("sets " + num(*n));
    if (auto n = number(*st, "bytes_written")) add("written " + formatBytes(*n));
    if (auto n = number(*st, "free_bytes")) add("free " + formatBytes(*n));
    if (auto n = number(*st, "write_errors")) add("write errors " + num(*n));
    if (!s.empty()) out << (text(*st, "session") ? "           " : "storage:   ") << s << "\n";
  }
  if (const json* h = member(status, "health")) {
    const std::string s = numbers(*h, {{"requests", "requests"},
                                       {"errors", "errors"},
                                       {"clients", "clients"},
                                       {"clients_rejected", "rejected"},
                                       {"clients_dropped", "dropped"}});
    if (!s.empty()) out << "socket:    " << s << "\n";
  }
  if (const json* p = member(status, "process")) process(out, *p);
  return out.str();
}

}  // namespace alignd::ctl
