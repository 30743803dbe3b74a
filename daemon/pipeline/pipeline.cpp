#include "daemon/pipeline/pipeline.h"

#include <pthread.h>

#include <spdlog/spdlog.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>

#include "daemon/core/clock.h"
#include "daemon/core/realtime.h"
#include "daemon/pipeline/stage_loop.h"

namespace alignd {

using namespace std::chrono_literals;

// Receives the pairer's decisions on the pairing thread.
class Pipeline::PairingStage final : public PairingOutput {
 public:
  explicit PairingStage(Pipeline& pipeline) : p_(pipeline) {}

  void onSet(const FrameSet& set) override {
    p_.setsPaired_.add(1);
    if (p_.pairQueue_->push(set) != SpscQueue<FrameSet>::PushResult::kPushed) {
      for (int c = 0; c < set.cameras; ++c) p_.sinks_[c]->release(set.frames[c]);
    }
  }
  void onUnmatched(Frame* frame) override {
    const int c = frame->info.camera;
    p_.sinks_[c]->stats().unmatched.fetch_add(1, std::memory_order_relaxed);
    p_.sinks_[c]->release(frame);
  }

 private:
  Pipeline& p_;
};

// The write stage's SetWriter at the bottom of its decorators: whichever
// session is open (`session new` switches it on the writer thread).
class Pipeline::CurrentSession final : public SetWriter {
 public:
  explicit CurrentSession(Pipeline& pipeline) : p_(pipeline) {}
  Status write(const SetItem& item) override { return p_.session_->write(item); }

 private:
  Pipeline& p_;
};

Pipeline::Pipeline(PipelineOptions options, std::vector<std::unique_ptr<FrameSource>> sources,
                   const RigAligner& aligner, std::unique_ptr<MapSet> initialMaps,
                   DisparitySource initialSource, StorageOptions storage)
    : options_(std::move(options)),
      sources_(std::move(sources)),
      aligner_(aligner),
      storageOptions_(std::move(storage)),
      cameras_(static_cast<int>(sources_.size())),
      initialMaps_(std::move(initialMaps)),
      initialSource_(initialSource),
      initialDisparityPx_(initialMaps_ ? initialMaps_->disparityPx : 0.0) {}

Pipeline::~Pipeline() {
  if (state_ == State::kRunning) {
    stop();
    (void)wait();
  }
}

Status Pipeline::start() {
  if (state_ != State::kCreated) return Status::error("pipeline: start() called twice");
  if (cameras_ < 2 || cameras_ > kMaxCameras) {
    return Status::error("pipeline: needs 2 to " + std::to_string(kMaxCameras) + " cameras, got " +
                         std::to_string(cameras_));
  }
  if (!initialMaps_ || static_cast<int>(initialMaps_->maps.size()) != cameras_) {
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
  if (options_.alignment.quality.enabled) {
    if (Status s = validateQualityOptions(options_.alignment.quality); !s) return s;
  }
  const AlignmentSettings& alignment = options_.alignment;
  PlannerOptions plannerOptions{alignment.remapper, alignment.trackDisparity, alignment.tracker,
                                options_.realignment.recordedSets};
  auto planner =
      DisparityPlanner::create(std::move(plannerOptions), aligner_, std::move(initialMaps_),
                               initialSource_, aligner_.outputSize(), type);
  if (!planner) return planner.status();
  planner_ = std::move(planner).value();
  if (Status s = allocateFramePath(rawSize, type); !s) return s;
  std::int64_t period = 0;
  for (const auto& src : sources_) period = std::max(period, src->framePeriodNs());
  if (period <= 0) period = 200'000'000;  // 5 FPS
  pairing_.cameras = cameras_;
  const PipelinePlumbing& plumbing = options_.plumbing;
  pairing_.toleranceNs = plumbing.pairingToleranceNs > 0 ? plumbing.pairingToleranceNs : period / 4;
  if (plumbing.overflow == OverflowPolicy::kDropNewest) {
    pairing_.maxWaitNs = plumbing.pairingMaxWaitNs > 0 ? plumbing.pairingMaxWaitNs : 2 * period;
  }

  auto session = SessionWriter::open(storageOptions_);
  if (!session) return session.status();
  session_ = std::move(session).value();
  setWriter_ = withFaults(options_.faults, std::make_unique<CurrentSession>(*this));
  {
    std::lock_guard lock(sessionInfoMutex_);
    sessionDir_ = session_->sessionDir().string();
  }

  startedMonoNs_ = monotonicNs();
  state_ = State::kRunning;
  planner_->start();
  writerThread_ = std::thread([this] { writerLoop(); });
  qualityThread_ = std::thread([this] { qualityLoop(); });
  alignThread_ = std::thread([this] { alignLoop(); });
  pairingThread_ = std::thread([this] { pairingLoop(); });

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

// Allocates (and pre-faults) everything the frame path uses, once.
Status Pipeline::allocateFramePath(cv::Size rawSize, int type) {
  const cv::Size outSize = aligner_.outputSize();
  const PipelinePlumbing& p = options_.plumbing;
  for (int c = 0; c < cameras_; ++c) {
    // storage.raw: each aligned set keeps its raw frames until written, so the
    // capture side keeps its own rawFramesPerCamera on top of those.
    const std::size_t rawFrames =
        p.rawFramesPerCamera + (storageOptions_.rawEnabled ? p.alignedSets : 0);
    rawPools_.push_back(std::make_unique<FramePool>(rawFrames, rawSize, type));
    alignedPools_.push_back(std::make_unique<FramePool>(p.alignedSets, outSize, type));
    captureQueues_.push_back(
        std::make_unique<SpscQueue<Frame*>>(p.queueDepth, p.overflow, &pairingWake_));
    sinks_.push_back(std::make_unique<CaptureSink>(
        c, *rawPools_.back(), *captureQueues_.back(), p.overflow, stopRequested_,
        [this](int camera, const std::string& reason, bool error) {
          onSourceEnded(camera, reason, error);
        }));
  }
  pairQueue_ = std::make_unique<SpscQueue<FrameSet>>(p.queueDepth, p.overflow, &alignWake_);
  qualityQueue_ = std::make_unique<SpscQueue<SetItem>>(p.queueDepth, p.overflow, &qualityWake_);
  writeQueue_ = std::make_unique<SpscQueue<SetItem>>(p.queueDepth, p.overflow, &writerWake_);
  // Quality meters sized for the aligned images once: measuring allocates nothing.
  auto quality = SetQuality::create(options_.alignment.quality, cameras_, outSize, type);
  if (!quality) return quality.status();
  quality_ = std::move(quality).value();
  return Status::ok();
}

void Pipeline::pairingLoop() {
  pthread_setname_np(pthread_self(), "alignd-pairing");
  applyRealtime(ThreadRole::kPairing);
  FramePairer pairer(pairing_);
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
  if (planner_) planner_->stop();
  state_ = State::kFinished;
  std::lock_guard lock(endMutex_);
  return outcome_;
}

void Pipeline::alignLoop() {
  pthread_setname_np(pthread_self(), "alignd-align");
  applyRealtime(ThreadRole::kAlign);
  std::array<Frame*, kMaxCameras> out{};
  runStage(*pairQueue_, alignWake_, pairingDone_, [&](FrameSet& raw) { alignSet(raw, out); });
  alignDone_.store(true, std::memory_order_release);
  qualityWake_.notify();
}

// One aligned buffer per camera; all or nothing.
bool Pipeline::acquireAligned(int cameras, std::array<Frame*, kMaxCameras>& out) {
  for (int c = 0; c < cameras; ++c) {
    out[c] = nullptr;
    for (;;) {
      const auto seenFree = alignedFreed_.epoch();
      out[c] = alignedPools_[c]->tryAcquire();
      if (out[c] != nullptr || options_.plumbing.overflow == OverflowPolicy::kDropNewest) break;
      alignedFreed_.waitFor(seenFree, 20ms);
    }
    if (out[c] == nullptr) {
      for (int k = 0; k < c; ++k) alignedPools_[k]->release(out[k]);
      return false;
    }
  }
  return true;
}

// The align stage, per set: plan, aligned buffers, remap, record, forward.
void Pipeline::alignSet(FrameSet& raw, std::array<Frame*, kMaxCameras>& out) {
  SetItem item;
  if (!planSet(raw, item.plan)) {
    releaseRaw(raw);
    return;
  }
  if (!acquireAligned(raw.cameras, out)) {
    alignStats_.droppedNoAlignedBuffer.add(1);
    releaseRaw(raw);
    return;
  }
  const MapSet& maps = *item.plan.maps;
  const std::int64_t t0 = monotonicNs();
  for (int c = 0; c < raw.cameras; ++c) {
    maps.maps[c].apply(raw.frames[c]->image, out[c]->image, {item.plan.offsetPx, 0.0, 0.0});
    out[c]->info = raw.frames[c]->info;
  }
  const std::int64_t t1 = monotonicNs();
  item.aligned = raw;
  for (int c = 0; c < raw.cameras; ++c) item.aligned.frames[c] = out[c];
  item.record.captureNs = raw.captureNs;
  item.record.disparityPx = item.plan.disparityPx();
  item.record.mapsDisparityPx = item.plan.mapsDisparityPx;
  item.record.offsetPx = item.plan.offsetPx;
  item.record.disparitySource = item.plan.source;
  item.record.alignNs = t1 - t0;
  item.aligned.disparityPx = item.record.disparityPx;
  item.aligned.disparitySource = item.record.disparitySource;
  item.aligned.alignNs = item.record.alignNs;
  if (storageOptions_.rawEnabled) {
    item.raw = raw;
  } else {
    releaseRaw(raw);
  }
  alignStats_.time.add(t1 - t0);
  alignStats_.aligned.add(1);
  forward(*qualityQueue_, std::move(item));
}

// The align stage's plan step, before any remap of the set: the planner's
// decision (maps, disparity on top, its source), passed through as it is. A
// measurement on this very set that adjusts its plan (zero-lag disparity:
// plan.offsetPx) belongs here. False: the run fails (why is logged).
bool Pipeline::planSet(FrameSet& raw, SetPlan& plan) {
  std::string why;
  if (planner_->plan(raw, plan, &why)) return true;
  failRun(why);
  return false;
}

void Pipeline::forward(SpscQueue<SetItem>& queue, SetItem&& item) {
  const FrameSet aligned = item.aligned;
  const FrameSet raw = item.raw;
  if (queue.push(std::move(item)) != SpscQueue<SetItem>::PushResult::kPushed) {
    writeStats_.notStored.add(1);
    releaseAligned(aligned);
    releaseRaw(raw);
  }
}

void Pipeline::qualityLoop() {
  pthread_setname_np(pthread_self(), "alignd-quality");
  runStage(*qualityQueue_, qualityWake_, alignDone_, [&](SetItem& item) {
    quality_->score(item.aligned, item.plan.maps->validOverlap, item.record);
    if (poseLookup_ != nullptr) item.record.pose = poseLookup_->poseAt(item.record.captureNs);
    planner_->observe(item.aligned, item.plan);
    forward(*writeQueue_, std::move(item));
  });
  qualityDone_.store(true, std::memory_order_release);
  writerWake_.notify();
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

void Pipeline::writerLoop() {
  pthread_setname_np(pthread_self(), "alignd-writer");
  applyRealtime(ThreadRole::kWriter);
  runStage(*writeQueue_, writerWake_, qualityDone_, [&](SetItem& item) {
    if (newSessionRequested_.exchange(false)) switchSession();
    if (paused_.load(std::memory_order_relaxed)) {
      writeStats_.notStored.add(1);
    } else {
      writeSet(item);
    }
    releaseAligned(item.aligned);
    releaseRaw(item.raw);
  });
  Status s = session_->close();
  if (!s) spdlog::error("storage: closing the session: {}", s.message());
}

void Pipeline::switchSession() {
  (void)session_->close();
  auto next = SessionWriter::open(storageOptions_);
  if (!next) {
    spdlog::error("cannot open a new session: {}", next.message());
    return;
  }
  session_ = std::move(next).value();
  const std::string dir = session_->sessionDir().string();
  {
    std::lock_guard lock(sessionInfoMutex_);
    sessionDir_ = dir;
  }
  spdlog::info("new session {}", dir);
  if (sessionOpened_) sessionOpened_(dir);  // outside the lock: file I/O
}

void Pipeline::writeSet(const SetItem& item) {
  const StorageCounters before = session_->counters();
  Status s = setWriter_->write(item);
  const StorageCounters& after = session_->counters();
  // Deltas: the writer's counters start again with each session.
  WriteStats& w = writeStats_;
  w.bytesWritten.add(after.bytesWritten - before.bytesWritten);
  w.writeErrors.add(after.writeErrors - before.writeErrors);
  w.fullEvents.add(after.fullEvents - before.fullEvents);
  w.freeBytes.set(after.freeBytes);
  w.state.set(session_->state());
  if (s) {
    w.written.add(1);
    w.latency.add(monotonicNs() - item.aligned.firstReceiptMonoNs);
    return;
  }
  w.notStored.add(1);
  ++errorsSinceLog_;
  const std::int64_t now = monotonicNs();
  // One line per interval with a count, never one line per frame.
  if (now - lastErrorLogNs_ > 5'000'000'000) {
    spdlog::error("storage: {} set(s) not written in the last interval: {}", errorsSinceLog_,
                  s.message());
    errorsSinceLog_ = 0;
    lastErrorLogNs_ = now;
  }
  std::lock_guard lock(sessionInfoMutex_);
  lastStorageError_ = s.message();
}

Status Pipeline::setDisparity(double disparityPx, DisparitySource source) {
  if (!planner_) return Status::error("pipeline: not running");
  return planner_->request(disparityPx, source);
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
    cam.sourceDrops = sourceDropsOf(cam.sourceCounters);
    if (c < static_cast<int>(sinks_.size())) {
      const CaptureStats& st = sinks_[c]->stats();
      cam.delivered = st.delivered.load(std::memory_order_relaxed);
      cam.droppedNoBuffer = st.droppedNoBuffer.load(std::memory_order_relaxed);
      cam.droppedQueueFull = st.droppedQueueFull.load(std::memory_order_relaxed);
      cam.notOk = st.notOk.load(std::memory_order_relaxed);
      cam.unmatched = st.unmatched.load(std::memory_order_relaxed);
      cam.lastFrameMonoNs = st.lastFrameMonoNs.load(std::memory_order_relaxed);
      cam.ended = st.ended.load(std::memory_order_relaxed);
    }
    s.cameras.push_back(std::move(cam));
  }
  for (int c = 0; c < static_cast<int>(captureQueues_.size()); ++c) {
    s.queues.push_back({"cam" + std::to_string(c) + "->pairing", captureQueues_[c]->counters()});
  }
  if (pairQueue_) s.queues.push_back({"pairing->align", pairQueue_->counters()});
  if (qualityQueue_) s.queues.push_back({"align->quality", qualityQueue_->counters()});
  if (writeQueue_) s.queues.push_back({"quality->write", writeQueue_->counters()});
  s.setsPaired = setsPaired_.load();
  s.align = alignStats_;
  if (quality_) s.quality = quality_->stats();
  s.quality.enabled = options_.alignment.quality.enabled;
  s.write = writeStats_;
  s.recordingPaused = paused_.load(std::memory_order_relaxed);
  {
    std::lock_guard lock(sessionInfoMutex_);
    s.sessionDir = sessionDir_;
    s.lastStorageError = lastStorageError_;
  }
  if (planner_) {
    s.planner = planner_->stats();
  } else {
    s.planner.disparityPx = initialDisparityPx_;
    s.planner.disparitySource = initialSource_;
  }
  s.tracking = options_.alignment.trackDisparity;
  s.trackEveryNFrames = options_.alignment.tracker.everyNFrames;
  s.startedMonoNs = startedMonoNs_;
  return s;
}

}  // namespace alignd
