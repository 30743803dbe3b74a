#include "daemon/app/health_bridge.h"
#include "daemon/core/realtime.h"

#include <pthread.h>
#include <sys/statvfs.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <string_view>
#include <utility>

#include <spdlog/spdlog.h>

#include "daemon/core/clock.h"

namespace alignd {

namespace {

constexpr std::int64_t kRateWindowNs = 10'000'000'000;   // "rate over the last 10 s"
constexpr std::int64_t kSampleEveryNs = 250'000'000;     // supervisor tick
constexpr std::int64_t kStatusEveryNs = 5'000'000'000;   // STATUS= refresh without a change
constexpr std::int64_t kDefaultStallNs = 5'000'000'000;  // no watchdog configured
// A lost camera counts as being reconnected while its source lost it or made
// a reconnection attempt within this long (releasing the lost camera and one
// attempt against an address nobody answers took 13 s in a VM under TCG).
constexpr std::int64_t kReconnectActivityNs = 60'000'000'000;
constexpr double kMaxAltitudeM = 1e6;

double seconds(std::int64_t ns) {
  return static_cast<double>(ns) / 1e9;
}

std::string fixed(double value, int decimals) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*f", decimals, value);
  return buf;
}

std::string bytesText(double bytes) {
  static constexpr const char* kUnits[] = {"B", "KiB", "MiB", "GiB", "TiB"};
  std::size_t unit = 0;
  while (bytes >= 1024.0 && unit + 1 < std::size(kUnits)) {
    bytes /= 1024.0;
    ++unit;
  }
  return fixed(bytes, unit == 0 ? 0 : 1) + " " + kUnits[unit];
}

std::uint64_t droppedOf(const PipelineSnapshot::Camera& c) {
  return c.droppedNoBuffer + c.droppedQueueFull + c.unmatched + c.notOk;
}

std::uint64_t counterOf(const SourceCounters& m, const char* key) {
  const auto it = m.find(key);
  return it == m.end() ? 0 : it->second;
}

// A source that knows whether its device answers (Aravis: "connected") says
// so; the others are taken as connected.
bool sourceConnected(const SourceCounters& m) {
  const auto it = m.find("connected");
  return it == m.end() || it->second != 0;
}

// Frame sets that went through the writer (stored or deliberately not): the
// pipeline flows.
std::uint64_t progressOf(const PipelineSnapshot& s) {
  return s.write.written.load() + s.write.notStored.load();
}

// The real-time settings asked for and what the kernel granted (null when
// the config asks for none).
nlohmann::json realtimeJson() {
  const RealtimeReport r = realtimeReport();
  if (!r.configured) return nullptr;
  nlohmann::json threads = nlohmann::json::array();
  for (const ThreadRtResult& t : r.threads) {
    threads.push_back({{"role", t.role},
                       {"cpus", formatCpuList(t.cpus)},
                       {"priority", t.priority},
                       {"affinity_applied", t.affinityApplied},
                       {"priority_applied", t.priorityApplied},
                       {"error", t.error}});
  }
  return {{"mlockall",
           {{"requested", r.lockMemoryRequested},
            {"applied", r.lockMemoryApplied},
            {"error", r.lockMemoryError}}},
          {"threads", std::move(threads)}};
}

std::optional<std::uint64_t> freeBytesAt(const std::string& dir) {
  if (dir.empty()) return std::nullopt;
  struct statvfs st {};
  if (statvfs(dir.c_str(), &st) != 0) return std::nullopt;
  return static_cast<std::uint64_t>(st.f_bavail) * static_cast<std::uint64_t>(st.f_frsize);
}

nlohmann::json percentiles(const LatencyWindow::Summary& s) {
  return nlohmann::json{{"p50", s.p50Ms},
                        {"p99", s.p99Ms},
                        {"mean", s.meanMs},
                        {"max", s.maxMs},
                        {"samples", s.count}};
}

bool parseNumber(const std::string& text, double& value) {
  char* end = nullptr;
  value = std::strtod(text.c_str(), &end);
  return !text.empty() && end != nullptr && *end == '\0' && std::isfinite(value);
}

}  // namespace

// --- PipelineHealth ----------------------------------------------------------

PipelineHealth::PipelineHealth(Pipeline& pipeline, const RigAligner& aligner,
                               const HealthBridgeOptions& options,
                               std::chrono::nanoseconds stallLimit)
    : pipeline_(pipeline),
      aligner_(aligner),
      options_(options),
      stallLimitNs_(stallLimit.count()),
      createdNs_(monotonicNs()) {
  lastProgressNs_ = createdNs_;
}

PipelineHealth::Sample PipelineHealth::sampleOf(const PipelineSnapshot& s, std::int64_t nowNs) {
  Sample out;
  out.tNs = nowNs;
  for (const auto& c : s.cameras) {
    out.delivered.push_back(c.delivered);
    out.dropped.push_back(droppedOf(c));
    out.incomplete.push_back(c.sourceDrops.incomplete);
  }
  out.writeErrors = s.write.writeErrors.load();
  out.setsNoBuffer = s.align.droppedNoAlignedBuffer.load();
  return out;
}

PipelineHealth::Derived PipelineHealth::deriveLocked(std::int64_t nowNs) {
  Derived d;
  d.snap = pipeline_.snapshot();
  d.now = sampleOf(d.snap, nowNs);

  // Rate samples: keep those within the window plus one older as the base.
  if (samples_.empty() || nowNs - samples_.back().tNs >= kSampleEveryNs) {
    samples_.push_back(d.now);
  }
  while (samples_.size() > 2 && nowNs - samples_[1].tNs >= kRateWindowNs) samples_.pop_front();
  for (const Sample& s : samples_) {
    if (nowNs - s.tNs <= kRateWindowNs && s.tNs < nowNs &&
        s.delivered.size() == d.now.delivered.size()) {
      d.base = &s;
      break;
    }
  }

  const std::uint64_t progress = progressOf(d.snap);
  if (progress != lastProgress_) {
    lastProgress_ = progress;
    lastProgressNs_ = nowNs;
  }
  d.freeBytes = freeBytesAt(d.snap.sessionDir);

  Assessment& a = d.assessment;
  a.firstSet = d.snap.align.aligned.load() > 0;
  a.stalledNs = std::max<std::int64_t>(0, nowNs - lastProgressNs_);
  a.flowing = progress > 0 && a.stalledNs <= stallLimitNs_;

  const std::int64_t startNs = d.snap.startedMonoNs > 0 ? d.snap.startedMonoNs : createdNs_;
  const std::int64_t uptimeNs = nowNs - startNs;
  const std::int64_t disconnectNs =
      static_cast<std::int64_t>(options_.disconnectAfter.count()) * 1'000'000;
  const bool pastReady =
      readyTimedOut_.load(std::memory_order_relaxed) ||
      uptimeNs >= static_cast<std::int64_t>(options_.readyTimeout.count()) * 1'000'000;

  // The flow first: it is what the watchdog and STATUS= are about.
  if (progress == 0) {
    if (pastReady) {
      a.reasons.push_back("no frame set aligned within the ready timeout (" +
                          fixed(static_cast<double>(options_.readyTimeout.count()) / 1000.0, 0) +
                          " s)");
    }
  } else if (!a.flowing) {
    a.reasons.push_back("no frame set written for " + fixed(seconds(a.stalledNs), 1) + " s");
  }
  reconnectActivity_.resize(d.snap.cameras.size(), 0);
  reconnectActivityNs_.resize(d.snap.cameras.size(), 0);
  for (std::size_t i = 0; i < d.snap.cameras.size(); ++i) {
    const auto& c = d.snap.cameras[i];
    const std::uint64_t activity = counterOf(c.sourceCounters, "connection_lost") +
                                   counterOf(c.sourceCounters, "reconnect_attempts");
    if (activity != reconnectActivity_[i]) {
      reconnectActivity_[i] = activity;
      reconnectActivityNs_[i] = nowNs;
    }
    if (!c.ended && !sourceConnected(c.sourceCounters) && activity > 0 &&
        nowNs - reconnectActivityNs_[i] <= kReconnectActivityNs) {
      a.reconnecting = true;
    }
  }
  for (std::size_t i = 0; i < d.snap.cameras.size(); ++i) {
    const auto& c = d.snap.cameras[i];
    const std::string who = "camera " + std::to_string(i) + " (" + c.source + ")";
    if (c.ended) {
      a.reasons.push_back(who + ": stream ended");
    } else if (!sourceConnected(c.sourceCounters)) {
      // A GigE camera another controller holds (one that was killed keeps it
      // until the camera's heartbeat timeout): why no frame comes meanwhile.
      const std::string waiting =
          counterOf(c.sourceCounters, "control_wait") > 0
              ? "; waiting for the camera's control privilege, held by another controller until "
                "the camera's heartbeat timeout (" +
                    std::to_string(counterOf(c.sourceCounters, "heartbeat_timeout_ms")) + " ms)"
              : std::string();
      a.reasons.push_back(
          who + ": not connected (connection lost: " +
          std::to_string(counterOf(c.sourceCounters, "connection_lost")) + "; reconnecting" +
          waiting + ")" +
          (c.lastFrameMonoNs != 0
               ? ", no frame for " + fixed(seconds(nowNs - c.lastFrameMonoNs), 1) + " s"
               : std::string()));
    } else if (c.lastFrameMonoNs == 0) {
      if (pastReady) a.reasons.push_back(who + ": no frame yet");
    } else if (nowNs - c.lastFrameMonoNs > disconnectNs) {
      a.reasons.push_back(who + ": no frame for " + fixed(seconds(nowNs - c.lastFrameMonoNs), 1) +
                          " s");
    }
    if (d.base != nullptr && d.now.dropped[i] > d.base->dropped[i]) {
      a.reasons.push_back(who + ": " + std::to_string(d.now.dropped[i] - d.base->dropped[i]) +
                          " frames dropped in the last " + fixed(seconds(nowNs - d.base->tNs), 0) +
                          " s");
    }
  }
  for (std::size_t i = 0; d.base != nullptr && i < d.snap.cameras.size(); ++i) {
    if (d.now.incomplete[i] > d.base->incomplete[i]) {
      a.reasons.push_back("camera " + std::to_string(i) + " (" + d.snap.cameras[i].source +
                          "): " + std::to_string(d.now.incomplete[i] - d.base->incomplete[i]) +
                          " incomplete frames dropped in the last " +
                          fixed(seconds(nowNs - d.base->tNs), 0) + " s");
    }
  }
  if (options_.trigger != nullptr && options_.trigger->lost()) {
    a.reasons.push_back("trigger " + options_.trigger->name() + ": lost (" +
                        options_.trigger->lostReason() + ")");
  }
  if (d.base != nullptr && d.now.setsNoBuffer > d.base->setsNoBuffer) {
    a.reasons.push_back("align: " + std::to_string(d.now.setsNoBuffer - d.base->setsNoBuffer) +
                        " frame sets dropped (no free aligned buffer) in the last 10 s");
  }
  if (d.base != nullptr && d.now.writeErrors > d.base->writeErrors) {
    a.reasons.push_back("storage: " + std::to_string(d.now.writeErrors - d.base->writeErrors) +
                        " write errors in the last 10 s (last: " + d.snap.lastStorageError + ")");
  }
  const bool noSpace = d.snap.write.state.load() == StorageState::kFull ||
                       (d.freeBytes && *d.freeBytes < options_.minFreeBytes) ||
                       (d.base != nullptr && d.now.writeErrors > d.base->writeErrors &&
                        d.snap.lastStorageError.find("No space left") != std::string::npos);
  if (noSpace && d.freeBytes) {
    a.reasons.push_back("storage: " + bytesText(static_cast<double>(*d.freeBytes)) +
                        " free, below the minimum of " +
                        bytesText(static_cast<double>(options_.minFreeBytes)));
  }

  const bool allEnded =
      !d.snap.cameras.empty() && std::all_of(d.snap.cameras.begin(), d.snap.cameras.end(),
                                             [](const auto& c) { return c.ended; });
  if (stopping_.load(std::memory_order_relaxed) || allEnded) {
    a.state = "stopping";  // asked to, or every source has ended: the run is draining
  } else if (noSpace) {
    a.state = "storage_full";
  } else if (progress == 0 && !pastReady) {
    a.state = "starting";
  } else if (!a.reasons.empty()) {
    a.state = "degraded";
  } else {
    a.state = "running";
  }
  return d;
}

PipelineHealth::Assessment PipelineHealth::assess(std::int64_t nowNs) {
  std::lock_guard lock(mutex_);
  return deriveLocked(nowNs).assessment;
}

std::int64_t PipelineHealth::lastProgressNs() {
  std::lock_guard lock(mutex_);
  return lastProgressNs_;
}

nlohmann::json PipelineHealth::status() {
  const std::int64_t now = monotonicNs();
  nlohmann::json doc = document(now);
  doc["process"] = toJson(processCost_.sample(now));
  return doc;
}

nlohmann::json PipelineHealth::document(std::int64_t nowNs) {
  std::lock_guard lock(mutex_);
  const Derived d = deriveLocked(nowNs);
  const PipelineSnapshot& s = d.snap;
  const Assessment& a = d.assessment;
  using nlohmann::json;

  const std::int64_t startNs = s.startedMonoNs > 0 ? s.startedMonoNs : createdNs_;
  const std::int64_t disconnectNs =
      static_cast<std::int64_t>(options_.disconnectAfter.count()) * 1'000'000;
  json cameras = json::array();
  std::uint64_t unmatched = 0;
  for (std::size_t i = 0; i < s.cameras.size(); ++i) {
    const auto& c = s.cameras[i];
    unmatched += c.unmatched;
    json cam{{"index", i},
             {"source", c.source},
             {"connected", !c.ended && sourceConnected(c.sourceCounters) &&
                               c.lastFrameMonoNs != 0 && nowNs - c.lastFrameMonoNs <= disconnectNs},
             {"ended", c.ended},
             {"frames", c.delivered},
             {"dropped",
              {{"no_buffer", c.droppedNoBuffer},
               {"queue_full", c.droppedQueueFull},
               {"unmatched", c.unmatched},
               {"not_ok", c.notOk},
               {"incomplete", c.sourceDrops.incomplete}}}};
    if (d.base != nullptr) {
      cam["rate_hz"] = static_cast<double>(d.now.delivered[i] - d.base->delivered[i]) /
                       seconds(nowNs - d.base->tNs);
    } else {
      cam["rate_hz"] = 0.0;
    }
    cam["last_frame_age_s"] =
        c.lastFrameMonoNs != 0 ? json(seconds(nowNs - c.lastFrameMonoNs)) : json(nullptr);
    cam["source_counters"] = c.sourceCounters;
    cameras.push_back(std::move(cam));
  }
  json queues = json::array();
  for (const auto& q : s.queues) {
    queues.push_back({{"name", q.name},
                      {"depth", q.counters.depth},
                      {"capacity", q.counters.capacity},
                      {"high_water", q.counters.highWater},
                      {"pushed", q.counters.pushed},
                      {"dropped", q.counters.dropped}});
  }
  json disparity{{"px", s.planner.disparityPx},
                 {"source", toString(s.planner.disparitySource)},
                 {"map_swaps", s.planner.mapSwaps}};
  // The flat-ground altitude this disparity stands for (Z = f·B/d).
  disparity["altitude_m"] = s.planner.disparityPx > 0.0
                                ? json(aligner_.altitudeForDisparity(s.planner.disparityPx))
                                : json(nullptr);
  if (requestedPx_ && std::fabs(*requestedPx_ - s.planner.disparityPx) > 1e-9) {
    disparity["pending_px"] = *requestedPx_;  // maps being rebuilt
  }
  // Disparity tracking (disparity mode auto); camera 1's tracker.
  disparity["tracker"] =
      s.tracking ? json{{"every_n_frames", s.trackEveryNFrames},
                        {"measurements", s.planner.measurements},
                        {"valid", s.planner.valid},
                        {"inliers", s.planner.inliers},
                        {"changes", s.planner.changes},
                        {"filter_ready", s.planner.filterReady},
                        {"filtered_px",
                         s.planner.filterReady ? json(s.planner.filteredPx) : json(nullptr)},
                        {"last_measured_px",
                         s.planner.valid > 0 ? json(s.planner.lastMeasuredPx) : json(nullptr)},
                        {"ground_tiles", s.planner.lastGroundTiles},
                        {"requested_px", s.planner.requestedPx},
                        {"swap_latency_ms", s.planner.swapLatencyMs},
                        {"cost_ms", percentiles(s.planner.cost)}}
                 : json(nullptr);
  // Per-set SSIM over the valid overlap: the rolling summary (null: disabled).
  json quality(nullptr);
  if (s.quality.enabled) {
    const bool any = s.quality.stats.windowCount > 0;
    quality = json{{"last", any ? json(s.quality.stats.last) : json(nullptr)},
                   {"mean", any ? json(s.quality.stats.mean) : json(nullptr)},
                   {"min", any ? json(s.quality.stats.min) : json(nullptr)},
                   {"flagged", s.quality.stats.flagged},
                   {"scored", s.quality.stats.count},
                   {"window", s.quality.stats.windowCount},
                   {"window_size", s.quality.window},
                   {"flag_below", s.quality.flagBelow},
                   {"scale", s.quality.scale},
                   {"cost_ms", percentiles(s.quality.cost)}};
  }
  json storage{{"session", s.sessionDir},
               {"recording", s.recordingPaused ? "paused" : "on"},
               {"sets_written", s.write.written.load()},
               {"sets_not_stored", s.write.notStored.load()},
               {"bytes_written", s.write.bytesWritten.load()},
               {"free_bytes", d.freeBytes ? json(*d.freeBytes) : json(nullptr)},
               {"write_errors", s.write.writeErrors.load()},
               {"last_error", s.lastStorageError}};

  json trigger(nullptr);
  if (options_.trigger != nullptr) {
    const bool lost = options_.trigger->lost();
    trigger = json{{"name", options_.trigger->name()},
                   {"lost", lost},
                   {"lost_reason", lost ? options_.trigger->lostReason() : std::string()},
                   {"edges", options_.trigger->log().count()},
                   {"counters", options_.trigger->counters()}};
  }
  return json{{"version", 1},
              {"state", a.state},
              {"reasons", a.reasons},
              {"uptime_s", seconds(nowNs - startNs)},
              {"cameras", std::move(cameras)},
              {"pairs",
               {{"made", s.setsPaired},
                {"unmatched", unmatched},
                {"aligned", s.align.aligned.load()},
                {"dropped_no_buffer", s.align.droppedNoAlignedBuffer.load()},
                {"last_age_s", seconds(a.stalledNs)}}},
              {"queues", std::move(queues)},
              {"align_ms", percentiles(s.align.time.summary())},
              {"latency_ms", percentiles(s.write.latency.summary())},
              {"disparity", std::move(disparity)},
              {"quality", std::move(quality)},
              {"storage", std::move(storage)},
              {"trigger", std::move(trigger)},
              {"realtime", realtimeJson()}};
}

std::string PipelineHealth::summaryLine(std::int64_t nowNs) {
  std::lock_guard lock(mutex_);
  const Derived d = deriveLocked(nowNs);
  const PipelineSnapshot& s = d.snap;
  std::string line = d.assessment.state;
  if (!d.assessment.reasons.empty()) line += ": " + d.assessment.reasons.front();
  if (d.assessment.reasons.size() > 1) {
    line += " (+" + std::to_string(d.assessment.reasons.size() - 1) + " more)";
  }
  line += " | " + std::to_string(s.write.written.load()) + " sets written";
  if (s.recordingPaused) line += " (recording paused)";
  if (d.base != nullptr && !s.cameras.empty()) {
    line += ", " +
            fixed(static_cast<double>(d.now.delivered[0] - d.base->delivered[0]) /
                      seconds(nowNs - d.base->tNs),
                  1) +
            " Hz";
  }
  line += " | d " + fixed(s.planner.disparityPx, 2) + " px (" +
          toString(s.planner.disparitySource) + ")";
  if (d.freeBytes) line += " | " + bytesText(static_cast<double>(*d.freeBytes)) + " free";
  return line;
}

ControlReply PipelineHealth::control(const std::vector<std::string>& words) {
  const std::string& verb = words.at(0);
  if (verb == "set") {
    double value = 0.0;
    if (words.size() != 3 || !parseNumber(words[2], value)) {
      return ControlReply::failure("usage: set disparity <px> | set altitude <m>");
    }
    if (words[1] == "disparity") {
      if (Status st = pipeline_.setDisparity(value, DisparitySource::kControl); !st) {
        return ControlReply::failure("set disparity " + words[2] + ": " + st.message());
      }
      {
        std::lock_guard lock(mutex_);
        requestedPx_ = value;
        requestedAltitudeM_.reset();
      }
      spdlog::info("control: disparity {:.3f} px requested", value);
      return ControlReply::success("disparity " + fixed(value, 3) +
                                       " px requested; new maps are swapped in between frame sets",
                                   {{"disparity_px", value}});
    }
    if (words[1] == "altitude") {
      if (!(value > 0.0 && value <= kMaxAltitudeM)) {
        return ControlReply::failure("set altitude " + words[2] +
                                     ": the altitude must be > 0 and <= 1e6 m");
      }
      const double px = aligner_.disparityForAltitude(value);
      if (Status st = pipeline_.setDisparity(px, DisparitySource::kAltitude); !st) {
        return ControlReply::failure("set altitude " + words[2] + " (disparity " + fixed(px, 3) +
                                     " px): " + st.message());
      }
      {
        std::lock_guard lock(mutex_);
        requestedPx_ = px;
        requestedAltitudeM_ = value;
      }
      spdlog::info("control: altitude {} m -> disparity {:.3f} px requested", value, px);
      return ControlReply::success("altitude " + fixed(value, 1) + " m: disparity " + fixed(px, 3) +
                                       " px requested; new maps are swapped in between frame sets",
                                   {{"altitude_m", value}, {"disparity_px", px}});
    }
    return ControlReply::failure("usage: set disparity <px> | set altitude <m>");
  }
  if (verb == "record" && words.size() == 2) {
    if (words[1] == "pause" || words[1] == "resume") {
      const bool pause = words[1] == "pause";
      pipeline_.pauseRecording(pause);
      spdlog::info("control: recording {}", pause ? "paused" : "resumed");
      return ControlReply::success(
          pause ? "recording paused; frame sets are aligned but not stored" : "recording resumed",
          {{"recording", pause ? "paused" : "on"}});
    }
  }
  if (verb == "session" && words.size() == 2 && words[1] == "new") {
    const std::string previous = pipeline_.snapshot().sessionDir;
    pipeline_.newSession();
    spdlog::info("control: new session requested (closing {})", previous);
    return ControlReply::success("a new session starts with the next frame set",
                                 {{"previous_session", previous}});
  }
  return ControlReply::failure("unknown control request");
}

std::vector<std::string> PipelineHealth::problemsSince(ProblemMark& mark, std::int64_t intervalNs) {
  const PipelineSnapshot s = pipeline_.snapshot();
  std::vector<std::string> lines;
  const std::string during = " in the last " + fixed(seconds(intervalNs), 0) + " s";
  mark.cameras.resize(s.cameras.size());
  for (std::size_t i = 0; i < s.cameras.size(); ++i) {
    const auto& c = s.cameras[i];
    const std::array<std::uint64_t, 4> now{c.droppedNoBuffer, c.droppedQueueFull, c.unmatched,
                                           c.notOk};
    static constexpr const char* kCause[] = {"no_buffer", "queue_full", "unmatched", "not_ok"};
    std::string causes;
    std::uint64_t total = 0;
    for (std::size_t k = 0; k < now.size(); ++k) {
      const std::uint64_t delta = now[k] - std::min(now[k], mark.cameras[i][k]);
      if (delta == 0) continue;
      total += delta;
      causes += (causes.empty() ? "" : ", ") + std::string(kCause[k]) + " " + std::to_string(delta);
    }
    if (total > 0 && intervalNs > 0) {
      lines.push_back("camera " + std::to_string(i) + " (" + c.source + "): " +
                      std::to_string(total) + " frames dropped" + during + " (" + causes + ")");
    }
    mark.cameras[i] = now;
  }
  const std::uint64_t noBuffer = s.align.droppedNoAlignedBuffer.load();
  const std::uint64_t writeErrors = s.write.writeErrors.load();
  if (noBuffer > mark.setsNoBuffer && intervalNs > 0) {
    lines.push_back("align: " + std::to_string(noBuffer - mark.setsNoBuffer) +
                    " frame sets dropped (no free aligned buffer)" + during);
  }
  if (writeErrors > mark.writeErrors && intervalNs > 0) {
    lines.push_back("storage: " + std::to_string(writeErrors - mark.writeErrors) + " write errors" +
                    during + "; last: " + s.lastStorageError);
  }
  mark.setsNoBuffer = noBuffer;
  mark.writeErrors = writeErrors;
  return lines;
}

// --- HealthBridge ------------------------------------------------------------

HealthBridge::HealthBridge(Pipeline& pipeline, const RigAligner& aligner,
                           HealthBridgeOptions options)
    : options_(std::move(options)), watchdogInterval_(SystemdNotifier::watchdogInterval()) {
  std::chrono::nanoseconds stall = options_.stallLimit;
  if (stall.count() <= 0) {
    stall = watchdogInterval_ ? std::chrono::nanoseconds(*watchdogInterval_) / 2
                              : std::chrono::nanoseconds(kDefaultStallNs);
  }
  health_ = std::make_unique<PipelineHealth>(pipeline, aligner, options_, stall);
  if (watchdogInterval_) watchdog_ = std::make_unique<WatchdogPolicy>(stall, monotonicNs());
}

HealthBridge::~HealthBridge() {
  stop();
}

Status HealthBridge::start() {
  if (thread_.joinable()) return Status::error("health: start() called twice");
  if (!options_.socketPath.empty()) {
    HealthServerOptions o;
    o.socketPath = options_.socketPath;
    o.maxClients = options_.maxClients;
    server_ = std::make_unique<HealthServer>(o, *health_);
    if (Status s = server_->start(); !s) {
      server_.reset();
      return s;
    }
  }
  if (watchdogInterval_) {
    spdlog::info("systemd watchdog: {} ms; WATCHDOG=1 only while frame sets flow",
                 std::chrono::duration_cast<std::chrono::milliseconds>(*watchdogInterval_).count());
  }
  thread_ = std::thread([this] { superviseLoop(); });
  return Status::ok();
}

void HealthBridge::beginStopping() {
  health_->setStopping();
  if (!stoppingSent_.exchange(true)) {
    if (Status s = notifier_.stopping(); !s) spdlog::warn("{}", s.message());
    if (Status s = notifier_.status("stopping: draining the queues, closing the session"); !s) {
      spdlog::warn("{}", s.message());
    }
  }
}

void HealthBridge::stop() {
  if (thread_.joinable()) {
    beginStopping();
    {
      std::lock_guard lock(mutex_);
      quit_ = true;
    }
    cv_.notify_all();
    thread_.join();
  }
  if (server_) server_->stop();
}

void HealthBridge::superviseLoop() {
  pthread_setname_np(pthread_self(), "alignd-notify");
  const std::int64_t pingEveryNs =
      watchdogInterval_ ? WatchdogPolicy::pingPeriod(*watchdogInterval_).count() : 0;
  const std::int64_t tickNs =
      pingEveryNs > 0 ? std::min<std::int64_t>(kSampleEveryNs, pingEveryNs) : kSampleEveryNs;
  const std::int64_t logEveryNs =
      static_cast<std::int64_t>(options_.problemLogInterval.count()) * 1'000'000;
  const std::int64_t readyTimeoutNs =
      static_cast<std::int64_t>(options_.readyTimeout.count()) * 1'000'000;
  const std::int64_t startNs = monotonicNs();

  bool ready = false;
  std::string lastState;
  std::int64_t lastStatusNs = 0;
  std::int64_t lastPingNs = 0;
  std::int64_t lastLogNs = startNs;
  PipelineHealth::ProblemMark problems;
  health_->problemsSince(problems, 0);  // the baseline

  auto send = [](const Status& s) {
    if (!s) spdlog::warn("{}", s.message());
  };

  std::unique_lock lock(mutex_);
  while (!quit_) {
    lock.unlock();
    const std::int64_t now = monotonicNs();
    const PipelineHealth::Assessment a = health_->assess(now);

    if (watchdog_) {
      // Progress as PipelineHealth saw it, on this thread's clock.
      watchdog_->onPairWritten(health_->lastProgressNs());
    }

    if (!ready && !stoppingSent_.load() && (a.firstSet || now - startNs >= readyTimeoutNs)) {
      if (!a.firstSet) {
        health_->setReadyTimedOut();
        spdlog::warn("no frame set aligned within {} s: reporting ready in state degraded",
                     options_.readyTimeout.count() / 1000.0);
      }
      send(notifier_.status(health_->summaryLine(now)));
      send(notifier_.ready());
      lastStatusNs = now;
      lastState = health_->assess(now).state;
      ready = true;
      if (watchdog_) watchdog_->arm(now);
    }

    if (ready && !stoppingSent_.load()) {
      if (a.state != lastState || now - lastStatusNs >= kStatusEveryNs) {
        if (a.state != lastState) {
          if (a.state == "running" || a.state == "starting") {
            spdlog::info("state {} (was {})", a.state, lastState);
          } else {
            spdlog::warn("state {} (was {}): {}", a.state, lastState,
                         a.reasons.empty() ? std::string("-") : a.reasons.front());
          }
        }
        send(notifier_.status(health_->summaryLine(now)));
        lastState = a.state;
        lastStatusNs = now;
      }
    }

    if (ready && watchdog_ && now - lastPingNs >= pingEveryNs) {
      lastPingNs = now;
      // A camera that is being reconnected is no hang: the daemon does what
      // it should, health says why no sets flow, and a restart would bring
      // the camera back no sooner. So the grace starts again while it is;
      // a reconnection that makes no attempt for kReconnectActivityNs (stuck
      // in a call) lets the stall limit run out as any other stall.
      if (a.reconnecting) watchdog_->arm(now);
      if (watchdog_->shouldPing(now)) send(notifier_.watchdog());
    }

    // Per-frame problems: one summary line per camera per interval.
    if (now - lastLogNs >= logEveryNs) {
      for (const std::string& line : health_->problemsSince(problems, now - lastLogNs)) {
        spdlog::warn("{}", line);
      }
      lastLogNs = now;
    }

    lock.lock();
    cv_.wait_for(lock, std::chrono::nanoseconds(tickNs), [this] { return quit_; });
  }
}

}  // namespace alignd
