#include "daemon/pipeline/pipeline.h"

#include <pthread.h>

#include <spdlog/spdlog.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>

#include "daemon/core/clock.h"
#include "daemon/core/realtime.h"

namespace alignd {

using namespace std::chrono_literals;

// The pipeline's end of one camera's hand-off. Called only on that source's
// capture thread (deliver/acquire/discard) — one producer per capture queue.
class Pipeline::CameraSink final : public FrameSink {
 public:
  CameraSink(Pipeline& pipeline, int camera) : p_(pipeline), camera_(camera) {}

  Frame* acquire() override {
    FramePool& pool = *p_.rawPools_[camera_];
    for (;;) {
      const auto seen = freed.epoch();
      if (Frame* f = pool.tryAcquire()) return f;
      if (p_.options_.overflow == OverflowPolicy::kDropNewest) {
        droppedNoBuffer.fetch_add(1, std::memory_order_relaxed);
        return nullptr;
      }
      if (p_.stopRequested_.load(std::memory_order_acquire)) return nullptr;
      freed.waitFor(seen, 20ms);
    }
  }

  void deliver(Frame* frame) override {
    frame->info.camera = camera_;
    lastFrameMonoNs.store(
        frame->info.hostMonotonicNs != 0 ? frame->info.hostMonotonicNs : monotonicNs(),
        std::memory_order_relaxed);
    delivered.fetch_add(1, std::memory_order_relaxed);
    if (frame->info.status != FrameStatus::kOk) {
      // Never aligned: sources count the cause; the frame goes back at once.
      notOk.fetch_add(1, std::memory_order_relaxed);
      release(frame);
      return;
    }
    const auto r = p_.captureQueues_[camera_]->push(frame);
    if (r != SpscQueue<Frame*>::PushResult::kPushed) {
      if (r == SpscQueue<Frame*>::PushResult::kDropped) {
        droppedQueueFull.fetch_add(1, std::memory_order_relaxed);
      }
      release(frame);
    }
  }

  void discard(Frame* frame) override { release(frame); }

  void endOfStream(const std::string& reason, bool error) override {
    if (ended.exchange(true)) return;
    p_.onSourceEnded(camera_, reason, error);
  }

  void release(Frame* frame) {
    p_.rawPools_[camera_]->release(frame);
    freed.notify();
  }

  Wakeup freed;  // a raw frame of this camera went back to the pool
  std::atomic<std::uint64_t> delivered{0}, droppedNoBuffer{0}, droppedQueueFull{0}, notOk{0};
  std::atomic<std::int64_t> lastFrameMonoNs{0};
  std::atomic<bool> ended{false};

 private:
  Pipeline& p_;
  const int camera_;
};

// Receives the pairer's decisions on the pairing thread.
class Pipeline::PairingStage final : public PairingOutput {
 public:
  explicit PairingStage(Pipeline& pipeline) : p_(pipeline) {}

  void onSet(const FrameSet& set) override {
    p_.setsPaired_.fetch_add(1, std::memory_order_relaxed);
    if (p_.pairQueue_->push(set) != SpscQueue<FrameSet>::PushResult::kPushed) {
      for (int c = 0; c < set.cameras; ++c) p_.sinks_[c]->release(set.frames[c]);
    }
  }
  void onUnmatched(Frame* frame) override {
    const int c = frame->info.camera;
    p_.unmatched_[c]->fetch_add(1, std::memory_order_relaxed);
    p_.sinks_[c]->release(frame);
  }

 private:
  Pipeline& p_;
};

Pipeline::Pipeline(PipelineOptions options, std::vector<std::unique_ptr<FrameSource>> sources,
                   const RigAligner& aligner, std::unique_ptr<MapSet> initialMaps,
                   DisparitySource initialSource, StorageOptions storage)
    : options_(options),
      sources_(std::move(sources)),
      aligner_(aligner),
      storageOptions_(std::move(storage)),
      cameras_(static_cast<int>(sources_.size())),
      maps_(std::move(initialMaps)) {
  disparityPx_.store(maps_ ? maps_->disparityPx : 0.0);
  disparitySource_.store(static_cast<int>(initialSource));
  for (int c = 0; c < cameras_; ++c) {
    unmatched_.push_back(std::make_unique<std::atomic<std::uint64_t>>(0));
  }
}

Pipeline::~Pipeline() {
  if (state_ == State::kRunning) {
    stop();
    (void)wait();
  }
  if (MapSet* m = mailbox_.exchange(nullptr)) delete m;
}

Status Pipeline::start() {
  if (state_ != State::kCreated) return Status::error("pipeline: start() called twice");
  if (cameras_ < 2 || cameras_ > kMaxCameras) {
    return Status::error("pipeline: needs 2 to " + std::to_string(kMaxCameras) + " cameras, got " +
                         std::to_string(cameras_));
  }
  if (!maps_ || static_cast<int>(maps_->maps.size()) != cameras_) {
    return Status::error("pipeline: the maps do not match the number of cameras");
  }
  const int type = sources_[0]->frameType();
  const cv::Size rawSize = sources_[0]->frameSize();
  for (int c = 0; c < cameras_; ++c) {
    if (sources_[c]->frameType() != type || sources_[c]->frameSize() != rawSize) {
      return Status::error("camera " + std::to_string(c) + " (" + sources_[c]->name() +
                           "): image size/depth differs from camera 0");
    }
  }

  if (Status s = prepareMaps(*maps_); !s) return s;
  if (options_.quality.enabled) {
    if (Status s = validateQualityOptions(options_.quality); !s) return s;
  }
  if (options_.trackDisparity) {
    if (Status s = validateTrackerOptions(options_.tracker); !s) return s;
  }
  if (!options_.recordedSets.empty() && options_.trackDisparity) {
    return Status::error(
        "pipeline: recorded disparities and disparity tracking exclude each other");
  }
  recordedMaps_.reserve(kRecordedMapCache);

  std::int64_t period = 0;
  for (const auto& s : sources_) period = std::max(period, s->framePeriodNs());
  if (period <= 0) period = 200'000'000;  // 5 FPS
  PairingOptions pairing;
  pairing.cameras = cameras_;
  pairing.toleranceNs = options_.pairingToleranceNs > 0 ? options_.pairingToleranceNs : period / 4;
  if (options_.overflow == OverflowPolicy::kDropNewest) {
    pairing.maxWaitNs = options_.pairingMaxWaitNs > 0 ? options_.pairingMaxWaitNs : 2 * period;
  }

  // Allocate (and pre-fault) everything the frame path uses, once.
  const cv::Size outSize = aligner_.outputSize();
  for (int c = 0; c < cameras_; ++c) {
    // storage.raw: each aligned set keeps its raw frames until written, so the
    // capture side keeps its own rawFramesPerCamera on top of those.
    const std::size_t rawFrames =
        options_.rawFramesPerCamera + (storageOptions_.rawEnabled ? options_.alignedSets : 0);
    rawPools_.push_back(std::make_unique<FramePool>(rawFrames, rawSize, type));
    alignedPools_.push_back(std::make_unique<FramePool>(options_.alignedSets, outSize, type));
    captureQueues_.push_back(
        std::make_unique<SpscQueue<Frame*>>(options_.queueDepth, options_.overflow, &pairingWake_));
    sinks_.push_back(std::make_unique<CameraSink>(*this, c));
  }
  pairQueue_ =
      std::make_unique<SpscQueue<FrameSet>>(options_.queueDepth, options_.overflow, &alignWake_);
  qualityQueue_ = std::make_unique<SpscQueue<AlignedSet>>(options_.queueDepth, options_.overflow,
                                                          &qualityWake_);
  writeQueue_ =
      std::make_unique<SpscQueue<AlignedSet>>(options_.queueDepth, options_.overflow, &writerWake_);
  // Quality meters and trackers, one per other camera, sized for the aligned
  // images once: measuring allocates nothing.
  for (int c = 1; c < cameras_; ++c) {
    if (options_.quality.enabled) {
      auto meter = SsimMeter::create(options_.quality, outSize, type);
      if (!meter) return Status::error("quality: " + meter.message());
      meters_.push_back(std::move(meter).value());
    }
    if (options_.trackDisparity) {
      TrackerOptions trackerOptions = options_.tracker;
      trackerOptions.focalBaselinePxM = aligner_.disparityForAltitude(1.0);  // f·B: rate limit
      auto tracker = DisparityTracker::create(trackerOptions, outSize, type,
                                              aligner_.alignedShiftPerPixel(c), maps_->disparityPx);
      if (!tracker) return Status::error("tracker: " + tracker.message());
      trackers_.push_back(std::move(tracker).value());
    }
  }
  if (options_.quality.enabled) {
    qualitySummary_ = std::make_unique<QualitySummary>(options_.quality.summaryWindow,
                                                       options_.quality.flagBelow);
  }
  tRequested_.store(maps_->disparityPx, std::memory_order_relaxed);
  trackerBasePx_ = maps_->disparityPx;
  trackerBaseSource_ = static_cast<DisparitySource>(disparitySource_.load());

  auto session = SessionWriter::open(storageOptions_);
  if (!session) return session.status();
  session_ = std::move(session).value();
  {
    std::lock_guard lock(sessionInfoMutex_);
    sessionDir_ = session_->sessionDir().string();
  }

  startedMonoNs_ = monotonicNs();
  state_ = State::kRunning;
  builderThread_ = std::thread([this] { mapBuilderLoop(); });
  writerThread_ = std::thread([this] { writerLoop(); });
  qualityThread_ = std::thread([this] { qualityLoop(); });
  alignThread_ = std::thread([this] { alignLoop(); });
  pairingThread_ = std::thread([this, pairing] {
    pthread_setname_np(pthread_self(), "alignd-pairing");
    applyRealtime(ThreadRole::kPairing);
    FramePairer pairer(pairing);
    PairingStage out(*this);
    for (;;) {
      const auto seen = pairingWake_.epoch();
      bool any = false;
      for (int c = 0; c < cameras_; ++c) {
        Frame* f = nullptr;
        while (captureQueues_[c]->tryPop(f)) {
          pairer.add(f, out);
          any = true;
        }
      }
      if (any) continue;
      if (sourcesStopped_.load(std::memory_order_acquire)) {
        bool empty = true;
        for (int c = 0; c < cameras_; ++c) empty = empty && captureQueues_[c]->depth() == 0;
        if (empty) break;
        continue;
      }
      pairingWake_.waitFor(seen, 100ms);
    }
    pairer.flush(out);
    pairingDone_.store(true, std::memory_order_release);
    alignWake_.notify();
  });

  // Start the sources last; unwind the ones already started if one fails.
  for (int c = 0; c < cameras_; ++c) {
    Status s = sources_[c]->start(*sinks_[c]);
    if (!s) {
      for (int k = c - 1; k >= 0; --k) sources_[k]->stop();
      stop();
      (void)wait();
      return Status::error("camera " + std::to_string(c) + ": " + s.message());
    }
  }
  return Status::ok();
}

void Pipeline::onSourceEnded(int camera, const std::string& reason, bool error) {
  std::lock_guard lock(endMutex_);
  if (error) outcome_.sourceError = true;
  if (!outcome_.message.empty()) outcome_.message += "; ";
  outcome_.message += reason;
  if (error) {
    spdlog::error("camera {}: {}", camera, reason);
  } else {
    spdlog::info("camera {}: {}", camera, reason);
  }
  sourcesEnded_.fetch_add(1, std::memory_order_acq_rel);
  endCv_.notify_all();
}

void Pipeline::stop() {
  stopRequested_.store(true, std::memory_order_release);
  std::lock_guard lock(endMutex_);
  endCv_.notify_all();
}

RunOutcome Pipeline::wait() {
  if (state_ != State::kRunning) return outcome_;
  {
    std::unique_lock lock(endMutex_);
    endCv_.wait(lock, [&] { return sourcesEnded_.load() > 0 || stopRequested_.load(); });
    // The other cameras' recordings end within a frame or two: let them finish
    // so that the last sets are not lost, but do not wait for a camera that
    // has nothing more to give.
    endCv_.wait_for(lock, 2s,
                    [&] { return sourcesEnded_.load() >= cameras_ || stopRequested_.load(); });
  }
  stopRequested_.store(true, std::memory_order_release);
  for (auto& q : captureQueues_) q->close();
  for (auto& s : sources_) s->stop();
  sourcesStopped_.store(true, std::memory_order_release);
  pairingWake_.notify();
  if (pairingThread_.joinable()) pairingThread_.join();
  if (alignThread_.joinable()) alignThread_.join();
  if (qualityThread_.joinable()) qualityThread_.join();
  if (writerThread_.joinable()) writerThread_.join();
  {
    std::lock_guard lock(builderMutex_);
    builderStop_ = true;
  }
  builderCv_.notify_all();
  if (builderThread_.joinable()) builderThread_.join();
  state_ = State::kFinished;
  std::lock_guard lock(endMutex_);
  return outcome_;
}

void Pipeline::alignLoop() {
  pthread_setname_np(pthread_self(), "alignd-align");
  applyRealtime(ThreadRole::kAlign);
  std::array<Frame*, kMaxCameras> out{};
  for (;;) {
    const auto seen = alignWake_.epoch();
    FrameSet raw;
    if (!pairQueue_->tryPop(raw)) {
      if (pairingDone_.load(std::memory_order_acquire) && pairQueue_->depth() == 0) break;
      alignWake_.waitFor(seen, 100ms);
      continue;
    }
    // New maps are swapped in between sets, never during one.
    if (MapSet* fresh = mailbox_.exchange(nullptr, std::memory_order_acq_rel)) {
      MapSet* old = maps_.release();
      maps_.reset(fresh);
      disparityPx_.store(fresh->disparityPx, std::memory_order_relaxed);
      disparitySource_.store(pendingSource_.load(std::memory_order_relaxed),
                             std::memory_order_relaxed);
      mapSwaps_.fetch_add(1, std::memory_order_relaxed);
      MapSet* expected = nullptr;
      if (!retired_.compare_exchange_strong(expected, old)) delete old;  // rare: builder behind
      builderCv_.notify_one();
    }
    if (!options_.recordedSets.empty() && !useRecordedSet(raw)) {
      for (int c = 0; c < raw.cameras; ++c) sinks_[c]->release(raw.frames[c]);
      continue;
    }
    // One aligned buffer per camera; all or nothing.
    bool ok = true;
    for (int c = 0; c < raw.cameras; ++c) {
      out[c] = nullptr;
      for (;;) {
        const auto seenFree = alignedFreed_.epoch();
        out[c] = alignedPools_[c]->tryAcquire();
        if (out[c] != nullptr || options_.overflow == OverflowPolicy::kDropNewest) break;
        alignedFreed_.waitFor(seenFree, 20ms);
      }
      if (out[c] == nullptr) {
        ok = false;
        for (int k = 0; k < c; ++k) alignedPools_[k]->release(out[k]);
        break;
      }
    }
    if (!ok) {
      setsNoAlignedBuffer_.fetch_add(1, std::memory_order_relaxed);
      for (int c = 0; c < raw.cameras; ++c) sinks_[c]->release(raw.frames[c]);
      continue;
    }
    const std::int64_t t0 = monotonicNs();
    for (int c = 0; c < raw.cameras; ++c) {
      maps_->maps[c].apply(raw.frames[c]->image, out[c]->image);
      out[c]->info = raw.frames[c]->info;
    }
    const std::int64_t t1 = monotonicNs();
    const bool keepRaw = storageOptions_.rawEnabled;
    if (!keepRaw) {
      for (int c = 0; c < raw.cameras; ++c) sinks_[c]->release(raw.frames[c]);
    }

    FrameSet aligned = raw;
    for (int c = 0; c < raw.cameras; ++c) aligned.frames[c] = out[c];
    aligned.disparityPx = maps_->disparityPx;
    aligned.disparitySource =
        static_cast<DisparitySource>(disparitySource_.load(std::memory_order_relaxed));
    aligned.alignNs = t1 - t0;
    alignTime_.add(t1 - t0);
    setsAligned_.fetch_add(1, std::memory_order_relaxed);
    const AlignedSet item{aligned, maps_->validOverlap, std::numeric_limits<double>::quiet_NaN(),
                          false, keepRaw ? raw : FrameSet{}};
    if (qualityQueue_->push(item) != SpscQueue<AlignedSet>::PushResult::kPushed) {
      setsNotStored_.fetch_add(1, std::memory_order_relaxed);
      releaseAligned(aligned);
      releaseRaw(item.raw);
    }
  }
  alignDone_.store(true, std::memory_order_release);
  qualityWake_.notify();
}

void Pipeline::qualityLoop() {
  pthread_setname_np(pthread_self(), "alignd-quality");
  for (;;) {
    const auto seen = qualityWake_.epoch();
    AlignedSet item;
    if (!qualityQueue_->tryPop(item)) {
      if (alignDone_.load(std::memory_order_acquire) && qualityQueue_->depth() == 0) break;
      qualityWake_.waitFor(seen, 100ms);
      continue;
    }
    const FrameSet& set = item.set;
    // A disparity from elsewhere (control socket, altitude): track on from there.
    if (set.disparitySource != DisparitySource::kTracked &&
        (set.disparityPx != trackerBasePx_ || set.disparitySource != trackerBaseSource_)) {
      for (auto& t : trackers_) t.reset(set.disparityPx);
      tRequested_.store(set.disparityPx, std::memory_order_relaxed);
    }
    trackerBasePx_ = set.disparityPx;
    trackerBaseSource_ = set.disparitySource;
    measureQuality(set, item.overlap, &item.ssim, &item.flagged);
    trackDisparity(set, item.overlap);
    if (writeQueue_->push(item) != SpscQueue<AlignedSet>::PushResult::kPushed) {
      setsNotStored_.fetch_add(1, std::memory_order_relaxed);
      releaseAligned(set);
      releaseRaw(item.raw);
    }
  }
  qualityDone_.store(true, std::memory_order_release);
  writerWake_.notify();
}

void Pipeline::measureQuality(const FrameSet& aligned, const cv::Rect& overlap, double* ssim,
                              bool* flagged) {
  *ssim = std::numeric_limits<double>::quiet_NaN();
  *flagged = false;
  if (meters_.empty()) return;
  const std::int64_t t0 = monotonicNs();
  // The set scores what its worst camera scores.
  double worst = std::numeric_limits<double>::infinity();
  for (int c = 1; c < aligned.cameras; ++c) {
    const double s = meters_[static_cast<std::size_t>(c - 1)].measure(
        aligned.frames[0]->image, aligned.frames[c]->image, overlap);
    if (std::isnan(s)) {
      worst = s;
      break;
    }
    worst = std::min(worst, s);
  }
  qualityTime_.add(monotonicNs() - t0);
  if (std::isnan(worst)) return;
  *ssim = worst;
  *flagged = meters_[0].flagged(worst);
  qualitySummary_->push(worst);
  const QualityStats q = qualitySummary_->stats();
  qLast_.store(q.last, std::memory_order_relaxed);
  qMean_.store(q.mean, std::memory_order_relaxed);
  qMin_.store(q.min, std::memory_order_relaxed);
  qWindowCount_.store(q.windowCount, std::memory_order_relaxed);
  qFlagged_.store(q.flagged, std::memory_order_relaxed);
  qCount_.store(q.count, std::memory_order_relaxed);
}

void Pipeline::trackDisparity(const FrameSet& aligned, const cv::Rect& overlap) {
  if (trackers_.empty()) return;
  const double inUse = aligned.disparityPx;  // of the maps that made the set
  const std::int64_t ts = aligned.frames[0]->info.timestampNs != 0
                              ? aligned.frames[0]->info.timestampNs
                              : aligned.firstCaptureMonoNs;
  // The first set made with the maps last asked for: how long they took to
  // come into use, which is how far ahead the next request predicts.
  if (swapPending_ && std::fabs(inUse - swapPendingPx_) < 1e-9) {
    swapPending_ = false;
    for (DisparityTracker& tracker : trackers_) tracker.observeSwapLatency(ts - swapPendingTs_);
    tSwapLatencyMs_.store(trackers_[0].swapLatencyS() * 1e3, std::memory_order_relaxed);
  }
  if (!trackers_[0].due(aligned.seq)) return;
  const std::int64_t t0 = monotonicNs();
  bool changed = false;
  std::array<double, kMaxCameras> ready{};
  int readyCount = 0;
  for (int c = 1; c < aligned.cameras; ++c) {
    DisparityTracker& tracker = trackers_[static_cast<std::size_t>(c - 1)];
    const DisparityTracker::Update u =
        tracker.update(aligned.frames[0]->image, aligned.frames[c]->image, overlap, inUse, ts);
    tMeasurements_.fetch_add(1, std::memory_order_relaxed);
    if (u.measurement.valid) tValid_.fetch_add(1, std::memory_order_relaxed);
    if (u.inlier) tInliers_.fetch_add(1, std::memory_order_relaxed);
    if (c == 1) {
      if (u.measurement.valid) {
        tMeasured_.store(u.measurement.disparityPx, std::memory_order_relaxed);
      }
      tGroundTiles_.store(u.measurement.groundTiles, std::memory_order_relaxed);
      tReady_.store(u.filterReady, std::memory_order_relaxed);
      if (u.filterReady) tFiltered_.store(u.filteredPx, std::memory_order_relaxed);
    }
    changed = changed || u.changed;
    if (u.filterReady) ready[static_cast<std::size_t>(readyCount++)] = u.filteredPx;
  }
  trackerTime_.add(monotonicNs() - t0);
  if (!changed || readyCount == 0) return;
  // One scalar aligns the whole rig: the median of the cameras' estimates.
  auto mid = ready.begin() + readyCount / 2;
  std::nth_element(ready.begin(), mid, ready.begin() + readyCount);
  const double px = *mid;
  // Rare (a move beyond the threshold); the builder holds its mutex only to
  // take the request, never while it builds.
  if (setDisparity(px, DisparitySource::kTracked)) {
    tChanges_.fetch_add(1, std::memory_order_relaxed);
    tRequested_.store(px, std::memory_order_relaxed);
    swapPending_ = true;  // a later request replaces an earlier one not yet in use
    swapPendingPx_ = px;
    swapPendingTs_ = ts;
  }
}

void Pipeline::releaseAligned(const FrameSet& set) {
  for (int c = 0; c < set.cameras; ++c) alignedPools_[c]->release(set.frames[c]);
  alignedFreed_.notify();
}

void Pipeline::releaseRaw(const FrameSet& raw) {
  for (int c = 0; c < raw.cameras; ++c) sinks_[c]->release(raw.frames[c]);
}

void Pipeline::failRun(const std::string& reason) {
  {
    std::lock_guard lock(endMutex_);
    outcome_.sourceError = true;
    if (!outcome_.message.empty()) outcome_.message += "; ";
    outcome_.message += reason;
  }
  spdlog::error("{}", reason);
  stop();
}

bool Pipeline::useRecordedSet(FrameSet& raw) {
  const std::uint64_t k = raw.frames[0]->info.sequence;
  for (int c = 1; c < raw.cameras; ++c) {
    if (raw.frames[c]->info.sequence != k) {
      failRun("re-alignment: frame " + std::to_string(k) + " of camera 0 was paired with frame " +
              std::to_string(raw.frames[c]->info.sequence) + " of camera " + std::to_string(c) +
              "; the recorded sets are rows of the same number");
      return false;
    }
  }
  if (k >= options_.recordedSets.size()) {
    failRun("re-alignment: frame " + std::to_string(k) + " has no recorded set (" +
            std::to_string(options_.recordedSets.size()) + " recorded)");
    return false;
  }
  const PipelineOptions::RecordedSet& r = options_.recordedSets[k];
  raw.seq = r.seq;
  disparitySource_.store(static_cast<int>(r.source), std::memory_order_relaxed);
  if (maps_->disparityPx == r.disparityPx) return true;
  std::unique_ptr<MapSet> next;
  for (auto& cached : recordedMaps_) {
    if (cached->disparityPx == r.disparityPx) {
      next = std::move(cached);
      cached = std::move(maps_);
      break;
    }
  }
  if (!next) {
    next = aligner_.buildMaps(r.disparityPx);
    if (!next || !prepareMaps(*next)) {
      failRun("re-alignment: cannot build maps for the recorded disparity " +
              std::to_string(r.disparityPx) + " px of set " + std::to_string(r.seq));
      return false;
    }
    if (recordedMaps_.size() == kRecordedMapCache) recordedMaps_.erase(recordedMaps_.begin());
    recordedMaps_.push_back(std::move(maps_));
  }
  maps_ = std::move(next);
  disparityPx_.store(maps_->disparityPx, std::memory_order_relaxed);
  mapSwaps_.fetch_add(1, std::memory_order_relaxed);
  return true;
}

void Pipeline::writerLoop() {
  pthread_setname_np(pthread_self(), "alignd-writer");
  applyRealtime(ThreadRole::kWriter);
  std::uint64_t errorsSinceLog = 0;
  std::int64_t lastErrorLogNs = 0;
  for (;;) {
    const auto seen = writerWake_.epoch();
    AlignedSet item;
    if (!writeQueue_->tryPop(item)) {
      if (qualityDone_.load(std::memory_order_acquire) && writeQueue_->depth() == 0) break;
      writerWake_.waitFor(seen, 100ms);
      continue;
    }
    const FrameSet& set = item.set;
    if (newSessionRequested_.exchange(false)) {
      (void)session_->close();
      auto next = SessionWriter::open(storageOptions_);
      if (next) {
        session_ = std::move(next).value();
        const std::string dir = session_->sessionDir().string();
        {
          std::lock_guard lock(sessionInfoMutex_);
          sessionDir_ = dir;
        }
        spdlog::info("new session {}", dir);
        if (sessionOpened_) sessionOpened_(dir);  // outside the lock: file I/O
      } else {
        spdlog::error("cannot open a new session: {}", next.message());
      }
    }
    if (paused_.load(std::memory_order_relaxed)) {
      setsNotStored_.fetch_add(1, std::memory_order_relaxed);
      releaseAligned(set);
      releaseRaw(item.raw);
      continue;
    }
    if (options_.injectWriteDelayMs > 0) {
      std::this_thread::sleep_for(std::chrono::milliseconds(options_.injectWriteDelayMs));
    }
    const StorageCounters before = session_->counters();
    const FrameSet* raw = item.raw.cameras > 0 ? &item.raw : nullptr;
    Status s = std::isnan(item.ssim) ? session_->write(set, std::nullopt, false, raw)
                                     : session_->write(set, item.ssim, item.flagged, raw);
    const StorageCounters& after = session_->counters();
    // Deltas: the writer's counters start again with each session.
    bytesWritten_.fetch_add(after.bytesWritten - before.bytesWritten, std::memory_order_relaxed);
    writeErrors_.fetch_add(after.writeErrors - before.writeErrors, std::memory_order_relaxed);
    fullEvents_.fetch_add(after.fullEvents - before.fullEvents, std::memory_order_relaxed);
    freeBytes_.store(after.freeBytes, std::memory_order_relaxed);
    storageState_.store(static_cast<int>(session_->state()), std::memory_order_relaxed);
    if (s) {
      setsWritten_.fetch_add(1, std::memory_order_relaxed);
      latency_.add(monotonicNs() - set.firstCaptureMonoNs);
    } else {
      setsNotStored_.fetch_add(1, std::memory_order_relaxed);
      ++errorsSinceLog;
      const std::int64_t now = monotonicNs();
      // One line per interval with a count, never one line per frame.
      if (now - lastErrorLogNs > 5'000'000'000) {
        spdlog::error("storage: {} set(s) not written in the last interval: {}", errorsSinceLog,
                      s.message());
        errorsSinceLog = 0;
        lastErrorLogNs = now;
      }
      std::lock_guard lock(sessionInfoMutex_);
      lastStorageError_ = s.message();
    }
    releaseAligned(set);
    releaseRaw(item.raw);
  }
  Status s = session_->close();
  if (!s) spdlog::error("storage: closing the session: {}", s.message());
}

Status Pipeline::prepareMaps(MapSet& maps) const {
  const int type = sources_[0]->frameType();
  for (std::size_t c = 0; c < maps.maps.size(); ++c) {
    if (Status s = maps.maps[c].useRemapper(options_.remapper, type); !s) {
      return Status::error("remapper '" + options_.remapper + "': " + s.message());
    }
  }
  return Status::ok();
}

void Pipeline::mapBuilderLoop() {
  pthread_setname_np(pthread_self(), "alignd-maps");
  std::unique_lock lock(builderMutex_);
  for (;;) {
    builderCv_.wait_for(lock, 1s, [&] {
      return builderStop_ || builderRequest_.has_value() || retired_.load() != nullptr;
    });
    if (MapSet* old = retired_.exchange(nullptr)) delete old;
    if (builderStop_) break;
    if (!builderRequest_) continue;
    const auto [px, source] = *builderRequest_;
    builderRequest_.reset();
    lock.unlock();
    auto maps = aligner_.buildMaps(px);
    if (Status s = prepareMaps(*maps); !s) {
      // Cannot happen for maps start() accepted; keep the maps in use.
      spdlog::error("maps for disparity {:.3f} px not used: {}", px, s.message());
      lock.lock();
      continue;
    }
    pendingSource_.store(static_cast<int>(source), std::memory_order_relaxed);
    // A map the align thread has not picked up yet is superseded.
    if (MapSet* stale = mailbox_.exchange(maps.release(), std::memory_order_acq_rel)) delete stale;
    lock.lock();
  }
}

Status Pipeline::setDisparity(double disparityPx, DisparitySource source) {
  if (!(disparityPx > -1000.0 && disparityPx < 1000.0)) {
    return Status::error("disparity must be a finite number of pixels within +-1000");
  }
  {
    std::lock_guard lock(builderMutex_);
    builderRequest_ = std::make_pair(disparityPx, source);
  }
  builderCv_.notify_one();
  return Status::ok();
}

void Pipeline::pauseRecording(bool paused) {
  paused_.store(paused, std::memory_order_relaxed);
}

void Pipeline::newSession() {
  newSessionRequested_.store(true, std::memory_order_relaxed);
}

PipelineSnapshot Pipeline::snapshot() const {
  PipelineSnapshot s;
  for (int c = 0; c < cameras_; ++c) {
    PipelineSnapshot::Camera cam;
    cam.source = sources_[c]->name();
    cam.sourceCounters = sources_[c]->counters();
    if (c < static_cast<int>(sinks_.size())) {
      const CameraSink& sink = *sinks_[c];
      cam.delivered = sink.delivered.load(std::memory_order_relaxed);
      cam.droppedNoBuffer = sink.droppedNoBuffer.load(std::memory_order_relaxed);
      cam.droppedQueueFull = sink.droppedQueueFull.load(std::memory_order_relaxed);
      cam.notOk = sink.notOk.load(std::memory_order_relaxed);
      cam.lastFrameMonoNs = sink.lastFrameMonoNs.load(std::memory_order_relaxed);
      cam.ended = sink.ended.load(std::memory_order_relaxed);
    }
    cam.unmatched = unmatched_[c]->load(std::memory_order_relaxed);
    s.cameras.push_back(std::move(cam));
  }
  for (int c = 0; c < static_cast<int>(captureQueues_.size()); ++c) {
    s.queues.push_back({"cam" + std::to_string(c) + "->pairing", captureQueues_[c]->counters()});
  }
  if (pairQueue_) s.queues.push_back({"pairing->align", pairQueue_->counters()});
  if (qualityQueue_) s.queues.push_back({"align->quality", qualityQueue_->counters()});
  if (writeQueue_) s.queues.push_back({"quality->write", writeQueue_->counters()});
  s.setsPaired = setsPaired_.load(std::memory_order_relaxed);
  s.setsAligned = setsAligned_.load(std::memory_order_relaxed);
  s.setsDroppedNoAlignedBuffer = setsNoAlignedBuffer_.load(std::memory_order_relaxed);
  s.setsWritten = setsWritten_.load(std::memory_order_relaxed);
  s.setsNotStored = setsNotStored_.load(std::memory_order_relaxed);
  s.writeErrors = writeErrors_.load(std::memory_order_relaxed);
  s.bytesWritten = bytesWritten_.load(std::memory_order_relaxed);
  s.storageState = static_cast<StorageState>(storageState_.load(std::memory_order_relaxed));
  s.storageFullEvents = fullEvents_.load(std::memory_order_relaxed);
  s.freeBytes = freeBytes_.load(std::memory_order_relaxed);
  s.recordingPaused = paused_.load(std::memory_order_relaxed);
  {
    std::lock_guard lock(sessionInfoMutex_);
    s.sessionDir = sessionDir_;
    s.lastStorageError = lastStorageError_;
  }
  s.disparityPx = disparityPx_.load(std::memory_order_relaxed);
  s.disparitySource =
      static_cast<DisparitySource>(disparitySource_.load(std::memory_order_relaxed));
  s.mapSwaps = mapSwaps_.load(std::memory_order_relaxed);
  s.alignTime = alignTime_.summary();
  s.quality.enabled = options_.quality.enabled;
  s.quality.scale = options_.quality.downscale;
  s.quality.window = options_.quality.summaryWindow;
  s.quality.flagBelow = options_.quality.flagBelow;
  s.quality.stats.last = qLast_.load(std::memory_order_relaxed);
  s.quality.stats.mean = qMean_.load(std::memory_order_relaxed);
  s.quality.stats.min = qMin_.load(std::memory_order_relaxed);
  s.quality.stats.windowCount = qWindowCount_.load(std::memory_order_relaxed);
  s.quality.stats.count = qCount_.load(std::memory_order_relaxed);
  s.quality.stats.flagged = qFlagged_.load(std::memory_order_relaxed);
  s.quality.cost = qualityTime_.summary();
  s.tracker.enabled = options_.trackDisparity;
  s.tracker.everyNFrames = options_.tracker.everyNFrames;
  s.tracker.measurements = tMeasurements_.load(std::memory_order_relaxed);
  s.tracker.valid = tValid_.load(std::memory_order_relaxed);
  s.tracker.inliers = tInliers_.load(std::memory_order_relaxed);
  s.tracker.changes = tChanges_.load(std::memory_order_relaxed);
  s.tracker.filterReady = tReady_.load(std::memory_order_relaxed);
  s.tracker.filteredPx = tFiltered_.load(std::memory_order_relaxed);
  s.tracker.lastMeasuredPx = tMeasured_.load(std::memory_order_relaxed);
  s.tracker.lastGroundTiles = tGroundTiles_.load(std::memory_order_relaxed);
  s.tracker.requestedPx = tRequested_.load(std::memory_order_relaxed);
  s.tracker.swapLatencyMs = tSwapLatencyMs_.load(std::memory_order_relaxed);
  s.tracker.cost = trackerTime_.summary();
  s.latency = latency_.summary();
  s.startedMonoNs = startedMonoNs_;
  return s;
}

}  // namespace alignd
