#pragma once

// Shared parts of the soak and overload tests: a real `alignd replay` watched
// from outside while it runs (its health socket and /proc/<pid>/status), the
// end-of-run summary it prints parsed into counters, and the check that the
// counters add up: every frame a camera captured was written or dropped for a
// named cause.

#include <gtest/gtest.h>
#include <poll.h>
#include <sys/socket.h>
#include <sys/types.h>
#include <sys/un.h>
#include <unistd.h>

#include <chrono>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "tests/support/process.h"

namespace alignd::test {

// One `status` request on the health socket (one JSON line back); nullopt when
// the daemon does not answer within a second (not up yet, or gone).
inline std::optional<nlohmann::json> queryHealth(const std::filesystem::path& socketPath) {
  const int fd = ::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
  if (fd < 0) return std::nullopt;
  sockaddr_un addr{};
  addr.sun_family = AF_UNIX;
  std::strncpy(addr.sun_path, socketPath.c_str(), sizeof(addr.sun_path) - 1);
  std::string in;
  bool ok = ::connect(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr) == 0 &&
            ::send(fd, "status\n", 7, MSG_NOSIGNAL) == 7;
  while (ok && in.find('\n') == std::string::npos) {
    pollfd p{fd, POLLIN, 0};
    if (::poll(&p, 1, 1000) != 1) break;
    char buf[16384];
    const ssize_t n = ::recv(fd, buf, sizeof buf, 0);
    if (n <= 0) break;
    in.append(buf, static_cast<std::size_t>(n));
  }
  ::close(fd);
  const std::size_t nl = in.find('\n');
  if (nl == std::string::npos) return std::nullopt;
  try {
    return nlohmann::json::parse(in.substr(0, nl));
  } catch (const nlohmann::json::exception&) {
    return std::nullopt;
  }
}

// VmRSS and VmHWM (peak RSS) of a running process, in KiB; nullopt once it is gone.
struct ProcMemory {
  long rssKiB = 0;
  long hwmKiB = 0;
};
inline std::optional<ProcMemory> readProcMemory(pid_t pid) {
  std::ifstream in("/proc/" + std::to_string(pid) + "/status");
  if (!in) return std::nullopt;
  ProcMemory m;
  bool rss = false, hwm = false;
  std::string line;
  while (std::getline(in, line)) {
    if (line.rfind("VmRSS:", 0) == 0) rss = std::sscanf(line.c_str(), "VmRSS: %ld", &m.rssKiB) == 1;
    if (line.rfind("VmHWM:", 0) == 0) hwm = std::sscanf(line.c_str(), "VmHWM: %ld", &m.hwmKiB) == 1;
  }
  if (!rss || !hwm) return std::nullopt;  // a zombie has no VmRSS
  return m;
}

// What the test saw at one moment of the run.
struct RunSample {
  std::uint64_t written = 0;  // health storage.sets_written
  ProcMemory memory;
  double latencyP50Ms = 0.0;  // health latency_ms.p50 (capture -> written)
  double latencyP99Ms = 0.0;  // health latency_ms.p99
  std::uint64_t latencySamples = 0;
  std::string state;
  std::vector<std::string> reasons;
};

// Samples health and memory every `every` until the process ends (or a
// liveness limit passes); a sample is kept only when both answered.
inline std::vector<RunSample> monitorRun(Process& p, const std::filesystem::path& socketPath,
                                         std::chrono::milliseconds every,
                                         std::chrono::minutes limit) {
  std::vector<RunSample> samples;
  const auto deadline = std::chrono::steady_clock::now() + limit;
  while (p.running() && std::chrono::steady_clock::now() < deadline) {
    const auto doc = queryHealth(socketPath);
    const auto mem = readProcMemory(p.pid());
    if (doc && mem) {
      RunSample s;
      s.written = doc->at("storage").at("sets_written").get<std::uint64_t>();
      s.memory = *mem;
      s.latencyP50Ms = doc->at("latency_ms").at("p50").get<double>();
      s.latencyP99Ms = doc->at("latency_ms").at("p99").get<double>();
      s.latencySamples = doc->at("latency_ms").at("samples").get<std::uint64_t>();
      s.state = doc->at("state").get<std::string>();
      s.reasons = doc->at("reasons").get<std::vector<std::string>>();
      samples.push_back(s);
    }
    std::this_thread::sleep_for(every);
  }
  return samples;
}

// The counters of alignd's end-of-run summary (daemon/app/run.cpp printSummary).
struct RunSummary {
  std::uint64_t paired = 0, aligned = 0, written = 0, notStored = 0;
  struct Camera {
    std::uint64_t frames = 0, unmatched = 0, dropped = 0, noBuffer = 0, queueFull = 0, notOk = 0;
  };
  std::vector<Camera> cameras;
  struct Queue {
    std::uint64_t pushed = 0, dropped = 0, highWater = 0, capacity = 0;
  };
  std::map<std::string, Queue> queues;  // by name, e.g. "quality->write"
  std::uint64_t noAlignedBuffer = 0;
  double latencyP50Ms = -1.0;
  double latencyP99Ms = -1.0;
};

// `alignd replay` of a flight (calibration.yml, cam0/, cam1/) into `out` at
// 80 m, health on `socket`, followed by `options`.
inline std::vector<std::string> replayArgv(const std::filesystem::path& flight,
                                           const std::filesystem::path& out,
                                           const std::filesystem::path& socket,
                                           const std::vector<std::string>& options) {
  std::vector<std::string> argv{alignd(),        "replay",
                                "--calibration", (flight / "calibration.yml").string(),
                                "--camera",      (flight / "cam0").string(),
                                "--camera",      (flight / "cam1").string(),
                                "--out",         out.string(),
                                "--socket",      socket.string(),
                                "--altitude",    "80"};
  argv.insert(argv.end(), options.begin(), options.end());
  return argv;
}

inline std::optional<RunSummary> parseSummary(const std::string& out) {
  RunSummary s;
  bool sets = false, align = false;
  std::istringstream lines(out);
  std::string line;
  while (std::getline(lines, line)) {
    const char* l = line.c_str();
    unsigned long long a = 0, b = 0, c = 0, d = 0, e = 0, f = 0;
    std::size_t index = 0;
    char name[64] = {};
    if (std::sscanf(l, "sets: %llu paired, %llu aligned, %llu written, %llu not stored", &a, &b, &c,
                    &d) == 4) {
      s.paired = a, s.aligned = b, s.written = c, s.notStored = d;
      sets = true;
    } else if (std::sscanf(l,
                           "camera %zu: %llu frames, %llu unmatched, %llu dropped (no buffer %llu, "
                           "queue full %llu, not ok %llu)",
                           &index, &a, &b, &c, &d, &e, &f) == 7) {
      if (index != s.cameras.size()) return std::nullopt;
      s.cameras.push_back({a, b, c, d, e, f});
    } else if (std::sscanf(
                   l, "queue %63[^:]: %llu pushed, %llu dropped (full), high water %llu of %llu",
                   name, &a, &b, &c, &d) == 5) {
      s.queues[name] = {a, b, c, d};
    } else if (std::sscanf(l, "align: %llu set(s) dropped", &a) == 1) {
      s.noAlignedBuffer = a;
      align = true;
    } else {
      double p50 = 0.0, p99 = 0.0;
      if (std::sscanf(l, "capture to written: p50 %lf ms, p99 %lf ms", &p50, &p99) == 2) {
        s.latencyP50Ms = p50;
        s.latencyP99Ms = p99;
      }
    }
  }
  if (!sets || !align || s.cameras.empty() || s.latencyP99Ms < 0.0) return std::nullopt;
  return s;
}

// Set-level drops after pairing, per cause (no write errors and no pause in
// these runs, so the writer itself stores every set it is given).
inline std::uint64_t setsDroppedAfterPairing(const RunSummary& s) {
  auto dropped = [&](const char* q) {
    const auto it = s.queues.find(q);
    return it == s.queues.end() ? 0 : it->second.dropped;
  };
  return s.noAlignedBuffer + dropped("pairing->align") + dropped("align->quality") +
         dropped("quality->write");
}

// Every frame each camera captured is accounted for exactly:
//   captured = written + no_buffer + queue_full + not_ok + unmatched
//              + no aligned buffer + dropped at pairing->align, align->quality, quality->write
// and `captured` is every frame of the replayed flight (the source never
// waited and never skipped one). Adds failures to the test.
inline void expectCountersAddUp(const RunSummary& s, std::uint64_t framesPerCamera,
                                const std::string& out) {
  const std::uint64_t afterPairing = setsDroppedAfterPairing(s);
  // The writer's "not stored" is exactly the queue drops behind the align stage.
  auto dropped = [&](const char* q) {
    const auto it = s.queues.find(q);
    return it == s.queues.end() ? 0 : it->second.dropped;
  };
  EXPECT_EQ(s.notStored, dropped("align->quality") + dropped("quality->write")) << out;
  EXPECT_EQ(s.paired, s.written + afterPairing) << out;
  EXPECT_EQ(s.aligned, s.paired - s.noAlignedBuffer - dropped("pairing->align")) << out;
  for (std::size_t c = 0; c < s.cameras.size(); ++c) {
    const RunSummary::Camera& cam = s.cameras[c];
    const std::uint64_t captured = cam.frames + cam.noBuffer;
    EXPECT_EQ(captured, framesPerCamera) << "camera " << c << ": every frame offered\n" << out;
    EXPECT_EQ(cam.dropped, cam.noBuffer + cam.queueFull + cam.notOk) << out;
    EXPECT_EQ(captured,
              s.written + cam.noBuffer + cam.queueFull + cam.notOk + cam.unmatched + afterPairing)
        << "camera " << c << ": captured = written + dropped per cause\n"
        << out;
    const auto q = s.queues.find("cam" + std::to_string(c) + "->pairing");
    ASSERT_NE(q, s.queues.end()) << out;
    EXPECT_EQ(cam.frames, q->second.pushed + cam.queueFull + cam.notOk) << out;
    EXPECT_EQ(q->second.dropped, cam.queueFull) << out;
  }
}

// The positive integer in environment variable `name`; `fallback` when it is
// unset (a value that is not a positive integer fails the test).
inline long envNumber(const char* name, long fallback) {
  const char* v = std::getenv(name);
  if (v == nullptr || *v == '\0') return fallback;
  char* end = nullptr;
  const long n = std::strtol(v, &end, 10);
  if (end == v || *end != '\0' || n <= 0) {
    ADD_FAILURE() << name << "='" << v << "' is not a positive integer; using " << fallback;
    return fallback;
  }
  return n;
}

}  // namespace alignd::test
