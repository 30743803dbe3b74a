#include "daemon/app/run.h"

#include <pthread.h>
#include <signal.h>
#include <spdlog/spdlog.h>

#include <opencv2/core/utility.hpp>

#include <cstdio>
#include <thread>

#include "daemon/align/calibration.h"
#include "daemon/align/reference_geometry.h"
#include "daemon/align/rig_aligner.h"
#include "daemon/app/health_bridge.h"
#include "daemon/app/provenance.h"
#include "daemon/app/session_replay.h"
#include "daemon/core/realtime.h"
#include "daemon/health/service_log.h"
#include "daemon/pipeline/pipeline.h"

namespace alignd {

namespace {

// Turns SIGINT/SIGTERM into Pipeline::stop() on a thread of its own (sigwait),
// so that no code runs in signal context. The signals are blocked in every
// thread: block them before any thread is started.
class SignalWatcher {
 public:
  SignalWatcher(Pipeline& pipeline, HealthBridge* health) : pipeline_(pipeline), health_(health) {
    sigemptyset(&set_);
    sigaddset(&set_, SIGINT);
    sigaddset(&set_, SIGTERM);
    sigaddset(&set_, SIGHUP);
    sigaddset(&set_, SIGUSR1);  // used to wake the watcher at the end
    thread_ = std::thread([this] { loop(); });
  }
  ~SignalWatcher() {
    done_ = true;
    pthread_kill(thread_.native_handle(), SIGUSR1);
    thread_.join();
  }
  static void blockInThisProcess() {
    sigset_t set;
    sigemptyset(&set);
    sigaddset(&set, SIGINT);
    sigaddset(&set, SIGTERM);
    sigaddset(&set, SIGHUP);
    sigaddset(&set, SIGUSR1);
    pthread_sigmask(SIG_BLOCK, &set, nullptr);
  }

 private:
  void loop() {
    while (!done_) {
      int sig = 0;
      if (sigwait(&set_, &sig) != 0) continue;
      if (sig == SIGINT || sig == SIGTERM) {
        spdlog::info("signal {}: stopping; draining the queues",
                     sig == SIGINT ? "SIGINT" : "SIGTERM");
        if (health_ != nullptr) health_->beginStopping();  // STOPPING=1
        pipeline_.stop();
      } else if (sig == SIGHUP) {
        spdlog::info("SIGHUP: logs reopened ({})", toString(reopenLogs()));
      }
    }
  }
  Pipeline& pipeline_;
  HealthBridge* health_;  // borrowed, may be null
  sigset_t set_{};
  std::atomic<bool> done_{false};
  std::thread thread_;
};

void printSummary(const PipelineSnapshot& s, const RigAligner& aligner) {
  std::printf("session: %s\n", s.sessionDir.c_str());
  std::printf("sets: %llu paired, %llu aligned, %llu written, %llu not stored\n",
              static_cast<unsigned long long>(s.setsPaired),
              static_cast<unsigned long long>(s.align.aligned.load()),
              static_cast<unsigned long long>(s.write.written.load()),
              static_cast<unsigned long long>(s.write.notStored.load()));
  for (std::size_t c = 0; c < s.cameras.size(); ++c) {
    const auto& cam = s.cameras[c];
    // The pipeline's drops, then the source's own (never delivered): together
    // with the frames delivered they are every frame the device was asked for.
    const SourceDrops& src = cam.sourceDrops;
    std::printf(
        "camera %zu: %llu frames, %llu unmatched, %llu dropped (no buffer %llu, queue full %llu, "
        "not ok %llu), %llu dropped by the source (incomplete %llu: missing packets %llu, timeout "
        "%llu; other %llu)  [%s]\n",
        c, static_cast<unsigned long long>(cam.delivered),
        static_cast<unsigned long long>(cam.unmatched),
        static_cast<unsigned long long>(cam.droppedNoBuffer + cam.droppedQueueFull + cam.notOk),
        static_cast<unsigned long long>(cam.droppedNoBuffer),
        static_cast<unsigned long long>(cam.droppedQueueFull),
        static_cast<unsigned long long>(cam.notOk), static_cast<unsigned long long>(src.total()),
        static_cast<unsigned long long>(src.incomplete),
        static_cast<unsigned long long>(src.missingPackets),
        static_cast<unsigned long long>(src.timeout), static_cast<unsigned long long>(src.other),
        cam.source.c_str());
  }
  // Where frames and sets were dropped between the stages (overflow policy).
  for (const auto& q : s.queues) {
    std::printf("queue %s: %llu pushed, %llu dropped (full), high water %zu of %zu\n",
                q.name.c_str(), static_cast<unsigned long long>(q.counters.pushed),
                static_cast<unsigned long long>(q.counters.dropped), q.counters.highWater,
                q.counters.capacity);
  }
  std::printf("align: %llu set(s) dropped (no free aligned buffer)\n",
              static_cast<unsigned long long>(s.align.droppedNoAlignedBuffer.load()));
  std::printf("disparity: %.3f px (%s; %.1f m above flat ground)\n", s.planner.disparityPx,
              toString(s.planner.disparitySource),
              aligner.altitudeForDisparity(s.planner.disparityPx));
  const LatencyWindow::Summary alignTime = s.align.time.summary();
  std::printf("align time per set: mean %.2f ms, p50 %.2f ms, p99 %.2f ms\n", alignTime.meanMs,
              alignTime.p50Ms, alignTime.p99Ms);
  if (s.quality.enabled) {
    std::printf(
        "quality: SSIM (1/%d scale) last %.4f, mean %.4f, min %.4f over %d set(s); %llu flagged "
        "below %.2f; cost per set mean %.2f ms, p99 %.2f ms\n",
        s.quality.scale, s.quality.stats.last, s.quality.stats.mean, s.quality.stats.min,
        s.quality.stats.windowCount, static_cast<unsigned long long>(s.quality.stats.flagged),
        s.quality.flagBelow, s.quality.cost.meanMs, s.quality.cost.p99Ms);
  }
  if (s.tracking) {
    std::printf(
        "tracker: %llu measurement(s), %llu valid, %llu inlier(s), %llu change(s); filtered %.3f "
        "px; cost per measured set mean %.2f ms, p99 %.2f ms\n",
        static_cast<unsigned long long>(s.planner.measurements),
        static_cast<unsigned long long>(s.planner.valid),
        static_cast<unsigned long long>(s.planner.inliers),
        static_cast<unsigned long long>(s.planner.changes), s.planner.filteredPx,
        s.planner.cost.meanMs, s.planner.cost.p99Ms);
  }
  const WriteStats& w = s.write;
  const LatencyWindow::Summary latency = w.latency.summary();
  std::printf("capture to written: p50 %.1f ms, p99 %.1f ms\n", latency.p50Ms, latency.p99Ms);
  if (w.fullEvents.load() > 0 || w.state.load() == StorageState::kFull) {
    std::printf("storage: full %llu time(s), now %s; %llu MiB free\n",
                static_cast<unsigned long long>(w.fullEvents.load()), toString(w.state.load()),
                static_cast<unsigned long long>(w.freeBytes.load() >> 20));
  }
  if (w.writeErrors.load() > 0) {
    std::printf("storage: %llu write errors, last: %s\n",
                static_cast<unsigned long long>(w.writeErrors.load()), s.lastStorageError.c_str());
  }
  std::fflush(stdout);
}

// The aligned frames' focal length in the output geometry (camera 0's own in
// reference mode, the common rectified one in rectified mode) as EXIF gives it:
// FocalLength in mm and the focal plane's pixels per mm, from the pixel pitch.
void setFocalTags(const RigAligner& aligner, const std::array<double, kMaxCameras>& pitchUm,
                  std::array<FrameTags, kMaxCameras>& tags) {
  for (int c = 0; c < aligner.cameraCount() && c < kMaxCameras; ++c) {
    const double pitchMm = pitchUm[static_cast<std::size_t>(c)] * 1e-3;
    if (pitchMm <= 0.0) continue;
    const cv::Matx33d k = aligner.mode() == AlignMode::kReference
                              ? aligner.calibration().cameras[0].K
                              : aligner.newCamera(c);
    FrameTags& t = tags[static_cast<std::size_t>(c)];
    t.focalLengthMm = k(0, 0) * pitchMm;
    t.focalPlaneXPerMm = 1.0 / pitchMm;
    t.focalPlaneYPerMm = k(1, 1) / (k(0, 0) * pitchMm);
  }
}

}  // namespace

int runAlignment(RunRequest request) {
#if !defined(__SANITIZE_THREAD__)  // under TSan main() keeps OpenCV on the calling thread
  cv::setNumThreads(
      request.pipeline.plumbing.workerThreads == 0 ? -1 : request.pipeline.plumbing.workerThreads);
  spdlog::info("OpenCV worker threads: {}", cv::getNumThreads());
#endif
  auto calibration = request.calibrationExtrinsics.empty()
                         ? loadCalibration(request.calibration)
                         : loadCalibration(request.calibration, request.calibrationExtrinsics);
  if (!calibration) {
    spdlog::error("{}", calibration.message());
    return kExitUsage;
  }
  const int cameras = static_cast<int>(request.sources.size());
  if (calibration->cameraCount() != cameras) {
    spdlog::error("calibration '{}' describes {} cameras, but {} are configured",
                  calibration->source, calibration->cameraCount(), cameras);
    return kExitUsage;
  }
  auto aligner = RigAligner::create(calibration.value(), request.align);
  if (!aligner) {
    spdlog::error("calibration '{}': {}", calibration->source, aligner.message());
    return kExitUsage;
  }
  if (const ReferenceGeometry* g = aligner->referenceGeometry()) {
    spdlog::info("align mode reference: reference lens moves pixels by up to {:.3f} px, {}",
                 g->referenceDistortionPx(),
                 g->referencePassthrough() ? "passed through" : "undistorted (one remap)");
  }

  // Before any source opens: Aravis starts its own threads in open(), and a
  // thread without the mask would take SIGINT and end the process.
  SignalWatcher::blockInThisProcess();
  // The trigger line before the sources, so that their first frames find its
  // edges; it is stopped after them (its destructor stops it on early returns).
  if (request.trigger != nullptr) {
    RigTrigger& trigger = *request.trigger;
    Status s = trigger.open();
    if (s) s = trigger.start();
    if (!s) {
      spdlog::error("trigger: {}", s.message());
      return kExitUsage;
    }
    spdlog::info("trigger {} started", trigger.name());
  }
  // Open every source; a source that cannot be opened is bad input.
  for (int c = 0; c < cameras; ++c) {
    FrameSource& src = *request.sources[c];
    Status s = src.open();
    if (!s) {
      spdlog::error("camera {}: {}", c, s.message());
      for (int k = c - 1; k >= 0; --k) request.sources[k]->stop();
      return kExitUsage;
    }
    if (src.frameSize() != calibration->imageSize) {
      spdlog::error("camera {} ({}): images are {}x{} but calibration '{}' is for {}x{}", c,
                    src.name(), src.frameSize().width, src.frameSize().height, calibration->source,
                    calibration->imageSize.width, calibration->imageSize.height);
      return kExitUsage;
    }
  }

  double px = request.disparity.px;
  DisparitySource source = DisparitySource::kFixed;
  const bool fromAltitude =
      request.disparity.mode == DisparityConfig::Mode::kAltitude ||
      (request.disparity.mode == DisparityConfig::Mode::kAuto && request.disparity.altitudeM > 0.0);
  if (fromAltitude) {
    px = aligner->disparityForAltitude(request.disparity.altitudeM);
    source = DisparitySource::kAltitude;
    spdlog::info("altitude {} m -> disparity {:.3f} px", request.disparity.altitudeM, px);
  }
  if (request.disparity.mode == DisparityConfig::Mode::kAuto) {
    request.pipeline.alignment.trackDisparity = true;
    spdlog::info("disparity tracking: starting at {:.3f} px, measuring every {} set(s)", px,
                 request.pipeline.alignment.tracker.everyNFrames);
  }
  if (request.pipeline.alignment.quality.enabled) {
    request.storage.ssimScale = request.pipeline.alignment.quality.downscale;
  }
  auto maps = aligner->buildMaps(px);
  request.storage.cameras = cameras;
  setFocalTags(aligner.value(), request.pixelPitchUm, request.storage.frameTags);
  if (request.storage.previewCrop.area() == 0) request.storage.previewCrop = maps->validOverlap;

  SignalWatcher::blockInThisProcess();
  // Before the pipeline's threads start: each applies its part first thing.
  if (request.realtime.wanted()) {
    setRealtimePolicy(request.realtime);
    const RealtimeReport rt = realtimeReport();
    if (rt.lockMemoryRequested && !rt.lockMemoryApplied) spdlog::warn("{}", rt.lockMemoryError);
  }
  Pipeline pipeline(request.pipeline, std::move(request.sources), aligner.value(), std::move(maps),
                    source, request.storage);
  Status started = pipeline.start();
  if (!started) {
    spdlog::error("{}", started.message());
    return kExitRuntime;
  }
  // How this recording was made, next to it (and next to every later session).
  const ProvenanceInput prov{request.commandLine, request.configFile, request.calibration,
                             request.calibrationExtrinsics,
                             alignmentRecord(request, aligner.value())};
  pipeline.onSessionOpened([prov](const std::string& dir) {
    if (Status s = writeProvenance(dir, prov); !s) spdlog::error("{}", s.message());
  });
  {
    if (Status s = writeProvenance(pipeline.snapshot().sessionDir, prov); !s) {
      spdlog::error("{}", s.message());
      pipeline.stop();
      pipeline.wait();
      return kExitRuntime;
    }
  }
  HealthBridgeOptions healthOptions;
  healthOptions.socketPath = request.socketPath;
  healthOptions.trigger = request.trigger.get();
  healthOptions.maxClients = request.healthMaxClients;
  healthOptions.readyTimeout =
      std::chrono::milliseconds(static_cast<std::int64_t>(request.readyTimeoutS * 1000));
  healthOptions.stallLimit =
      std::chrono::milliseconds(static_cast<std::int64_t>(request.stallLimitS * 1000));
  healthOptions.minFreeBytes = request.storage.minFreeBytes;
  HealthBridge health(pipeline, aligner.value(), healthOptions);
  if (Status s = health.start(); !s) {
    spdlog::error("{}", s.message());
    pipeline.stop();
    pipeline.wait();
    return kExitRuntime;
  }
  SignalWatcher signals(pipeline, &health);
  RunOutcome outcome = pipeline.wait();
  health.stop();  // STOPPING=1, socket removed
  // The trigger after the sources (Pipeline::wait() stopped them).
  if (request.trigger != nullptr) request.trigger->stop();
  const PipelineSnapshot snap = pipeline.snapshot();
  printSummary(snap, aligner.value());
  for (const ThreadRtResult& t : realtimeReport().threads) {
    if (!t.error.empty()) spdlog::warn("realtime {} thread: {}", t.role, t.error);
  }
  if (outcome.sourceError) {
    spdlog::error("run ended by a source error: {}; everything written so far is intact",
                  outcome.message);
    return kExitRuntime;
  }
  if (snap.write.writeErrors.load() > 0) return kExitRuntime;
  return kExitOk;
}

}  // namespace alignd
