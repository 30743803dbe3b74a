#pragma once

#include <array>
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "daemon/align/rig_aligner.h"
#include "daemon/core/status.h"
#include "daemon/health/health_provider.h"
#include "daemon/health/health_server.h"
#include "daemon/health/process_cost.h"
#include "daemon/health/systemd_notifier.h"
#include "daemon/health/watchdog_policy.h"
#include "daemon/pipeline/pipeline.h"
#include "drivers/gpio/rig_trigger.h"

namespace alignd {

struct HealthBridgeOptions {
  // Health and control socket; empty: none (the supervisor still runs).
  std::string socketPath;
  int maxClients = 32;
  // READY=1 is sent when the first frame set is aligned, or when this much
  // time has passed without one (then in state "degraded", so that systemd
  // does not fail the start of a daemon whose cameras are late; the watchdog
  // takes over from there).
  std::chrono::milliseconds readyTimeout{30'000};
  // No frame set through the writer for longer than this is a stall: state
  // "degraded" and no WATCHDOG=1. 0: half the watchdog interval (WATCHDOG_USEC),
  // or 5 s when the service has no watchdog.
  std::chrono::milliseconds stallLimit{0};
  // A camera without a new frame for this long is reported not connected.
  std::chrono::milliseconds disconnectAfter{3'000};
  // Free space on the session's file system below this is "storage_full".
  std::uint64_t minFreeBytes = 256ull << 20;
  // Per-frame problems (drops, write errors) are logged as one summary line
  // per camera per interval, never one line per frame.
  std::chrono::milliseconds problemLogInterval{10'000};
  // The rig's trigger line (config `trigger:`), borrowed; null: none. Its
  // counters go into the document's "trigger", its loss into the reasons.
  const RigTrigger* trigger = nullptr;
};

// The pipeline seen by the health server (HealthProvider): status() builds
// the status document (schema in daemon/health/README.md) from
// Pipeline::snapshot(); control() calls Pipeline::setDisparity /
// pauseRecording / newSession, which return at once (maps are rebuilt off the
// frame path). Also derives the daemon's state and reasons, for the document
// and for the HealthBridge's sd_notify decisions.
//
// Thread safety: every method may be called from any thread; a mutex (control
// path only, never taken by the frame path) guards the rate samples and the
// requested settings. The pipeline and the aligner are borrowed and must
// outlive this object.
class PipelineHealth final : public HealthProvider {
 public:
  struct Assessment {
    std::string state;  // starting, running, degraded, storage_full, stopping
    std::vector<std::string> reasons;
    bool flowing = false;        // a frame set went through the writer within the stall limit
    bool firstSet = false;       // at least one frame set was aligned
    std::int64_t stalledNs = 0;  // since the last frame set (or since start)
    // A lost camera is being reconnected: it is not connected and its source
    // lost it or made a reconnection attempt within the last minute.
    bool reconnecting = false;
  };

  PipelineHealth(Pipeline& pipeline, const RigAligner& aligner, const HealthBridgeOptions& options,
                 std::chrono::nanoseconds stallLimit);

  nlohmann::json status() override;
  ControlReply control(const std::vector<std::string>& words) override;

  // Takes a counter sample (rates over the last 10 s) and assesses the state.
  Assessment assess(std::int64_t nowNs);
  // The status document as of nowNs.
  nlohmann::json document(std::int64_t nowNs);
  // One line for systemd's STATUS=.
  std::string summaryLine(std::int64_t nowNs);

  // Counters at the last problem summary.
  struct ProblemMark {
    std::vector<std::array<std::uint64_t, 4>> cameras;  // no_buffer, queue_full, unmatched, not_ok
    std::uint64_t writeErrors = 0;
    std::uint64_t setsNoBuffer = 0;
  };
  // One line per camera (and for align, storage) whose problem counters grew
  // since `mark`, naming the counts by cause; updates `mark`. intervalNs is the
  // time since the last call (for the text; 0: only set the baseline).
  std::vector<std::string> problemsSince(ProblemMark& mark, std::int64_t intervalNs);

  void setStopping() { stopping_.store(true, std::memory_order_relaxed); }
  void setReadyTimedOut() { readyTimedOut_.store(true, std::memory_order_relaxed); }
  // The time of the last frame set through the writer (monotonic ns).
  std::int64_t lastProgressNs();

 private:
  struct Sample {
    std::int64_t tNs = 0;
    std::vector<std::uint64_t> delivered;   // per camera
    std::vector<std::uint64_t> dropped;     // per camera, every cause
    std::vector<std::uint64_t> incomplete;  // per camera: dropped by the source as incomplete
    std::uint64_t writeErrors = 0;
    std::uint64_t setsNoBuffer = 0;
  };
  struct Derived {
    PipelineSnapshot snap;
    Sample now;
    const Sample* base = nullptr;  // oldest sample within the rate window (or nullptr)
    std::optional<std::uint64_t> freeBytes;
    Assessment assessment;
  };

  Derived deriveLocked(std::int64_t nowNs);
  static Sample sampleOf(const PipelineSnapshot& s, std::int64_t nowNs);

  Pipeline& pipeline_;
  const RigAligner& aligner_;
  HealthBridgeOptions options_;
  std::int64_t stallLimitNs_;
  std::int64_t createdNs_;
  std::atomic<bool> stopping_{false};
  std::atomic<bool> readyTimedOut_{false};
  // The status document's "process" member: sampled by status() only, i.e.
  // on the health server's thread, between its requests.
  ProcessCostMeter processCost_;

  std::mutex mutex_;
  std::deque<Sample> samples_;
  std::uint64_t lastProgress_ = 0;
  std::int64_t lastProgressNs_ = 0;
  // Per camera: its source's connection_lost + reconnect_attempts and when
  // that sum last moved.
  std::vector<std::uint64_t> reconnectActivity_;
  std::vector<std::int64_t> reconnectActivityNs_;
  std::optional<double> requestedPx_;
  std::optional<double> requestedAltitudeM_;
};

// Everything the service side of a run needs beside the pipeline: the health
// socket (HealthServer on a PipelineHealth) and a supervisor thread that tells
// systemd READY=1, STATUS=, WATCHDOG=1 (only while frame sets flow, decided by
// WatchdogPolicy, or while a lost camera is being reconnected) and STOPPING=1,
// and logs per-frame problems as one summary line per interval.
//
// State machine: created -> start() -> running -> beginStopping() (STOPPING=1,
// state "stopping"; the socket keeps answering) -> stop() (thread joined,
// socket removed). stop() also sends STOPPING=1 when beginStopping() was not
// called, is idempotent, and runs in the destructor.
//
// Thread safety: start() and stop() from the control (main) thread;
// beginStopping() from any thread (the signal watcher). Borrows the pipeline
// and the aligner: both must outlive stop().
class HealthBridge {
 public:
  HealthBridge(Pipeline& pipeline, const RigAligner& aligner, HealthBridgeOptions options);
  ~HealthBridge();
  HealthBridge(const HealthBridge&) = delete;
  HealthBridge& operator=(const HealthBridge&) = delete;

  // Opens the socket (if one is configured) and starts the supervisor. An
  // error names the socket and the reason; nothing is left running then.
  Status start();
  void beginStopping();
  void stop();

  PipelineHealth& health() { return *health_; }

 private:
  void superviseLoop();

  HealthBridgeOptions options_;
  std::optional<std::chrono::microseconds> watchdogInterval_;
  std::unique_ptr<PipelineHealth> health_;
  std::unique_ptr<HealthServer> server_;
  SystemdNotifier notifier_;
  std::unique_ptr<WatchdogPolicy> watchdog_;

  std::mutex mutex_;
  std::condition_variable cv_;
  bool quit_ = false;
  std::atomic<bool> stoppingSent_{false};
  std::thread thread_;
};

}  // namespace alignd
