#include "daemon/pipeline/planner/disparity_planner.h"

#include <pthread.h>

#include <spdlog/spdlog.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>

#include "daemon/core/clock.h"

namespace alignd {

using namespace std::chrono_literals;

DisparityPlanner::DisparityPlanner(PlannerOptions options, const RigAligner& aligner, int type)
    : options_(std::move(options)), aligner_(aligner), type_(type) {}

Result<std::unique_ptr<DisparityPlanner>> DisparityPlanner::create(PlannerOptions options,
                                                                   const RigAligner& aligner,
                                                                   std::unique_ptr<MapSet> initial,
                                                                   DisparitySource initialSource,
                                                                   cv::Size alignedSize, int type) {
  if (!initial) return Status::error("planner: no initial maps");
  std::unique_ptr<DisparityPlanner> p(new DisparityPlanner(std::move(options), aligner, type));
  if (Status s = p->prepare(*initial); !s) return s;
  if (p->options_.trackDisparity) {
    if (Status s = validateTrackerOptions(p->options_.tracker); !s) return s;
  }
  if (!p->options_.recordedSets.empty() && p->options_.trackDisparity) {
    return Status::error(
        "pipeline: recorded disparities and disparity tracking exclude each other");
  }
  const double px = initial->disparityPx;
  const int cameras = static_cast<int>(initial->maps.size());
  if (p->options_.trackDisparity) {
    TrackerOptions trackerOptions = p->options_.tracker;
    trackerOptions.focalBaselinePxM = aligner.disparityForAltitude(1.0);  // f·B: rate limit
    for (int c = 1; c < cameras; ++c) {
      auto tracker = DisparityTracker::create(trackerOptions, alignedSize, type,
                                              aligner.alignedShiftPerPixel(c), px);
      if (!tracker) return Status::error("tracker: " + tracker.message());
      p->trackers_.push_back(std::move(tracker).value());
    }
  }
  if (!p->options_.recordedSets.empty()) {
    p->recordedQueue_ = std::make_unique<SpscQueue<RecordedMaps>>(
        kRecordedAhead, OverflowPolicy::kBlock, &p->recordedReady_);
  }
  p->initialPx_ = px;
  p->current_ = p->adopt(std::move(initial));
  p->source_ = initialSource;
  p->disparityPx_.store(px);
  p->disparitySource_.store(static_cast<int>(initialSource));
  p->tRequested_.store(px, std::memory_order_relaxed);
  p->trackerBasePx_ = px;
  p->trackerBaseSource_ = initialSource;
  return p;
}

DisparityPlanner::~DisparityPlanner() {
  stop();
  if (MapSet* m = mailbox_.exchange(nullptr)) delete m;
  recordedQueue_.reset();
  current_.reset();
  retired_.freeRetired();
}

Status DisparityPlanner::prepare(MapSet& maps) const {
  for (std::size_t c = 0; c < maps.maps.size(); ++c) {
    if (Status s = maps.maps[c].useRemapper(options_.remapper, type_); !s) {
      return Status::error("remapper '" + options_.remapper + "': " + s.message());
    }
  }
  return Status::ok();
}

SharedRef<const MapSet> DisparityPlanner::adopt(std::unique_ptr<MapSet> maps) {
  return SharedRef<const MapSet>::adopt(maps.release(), retired_);
}

void DisparityPlanner::start() {
  builderThread_ = std::thread([this] { builderLoop(); });
}

void DisparityPlanner::stop() {
  {
    std::lock_guard lock(builderMutex_);
    builderStop_ = true;
  }
  builderCv_.notify_all();
  if (recordedQueue_) recordedQueue_->close();
  if (builderThread_.joinable()) builderThread_.join();
}

bool DisparityPlanner::plan(FrameSet& raw, SetPlan& plan, std::string* why) {
  if (!options_.recordedSets.empty()) {
    if (!planRecorded(raw, why)) return false;
  } else {
    swapInLive();
  }
  plan.maps = current_;
  plan.mapsDisparityPx = current_->disparityPx;
  plan.offsetPx = offsetPx_;
  plan.source = source_;
  return true;
}

// New maps are swapped in between sets, never during one.
void DisparityPlanner::swapInLive() {
  MapSet* fresh = mailbox_.exchange(nullptr, std::memory_order_acq_rel);
  if (fresh == nullptr) return;
  current_ = adopt(std::unique_ptr<MapSet>(fresh));  // the old maps retire with their last set
  source_ = static_cast<DisparitySource>(pendingSource_.load(std::memory_order_relaxed));
  disparityPx_.store(fresh->disparityPx, std::memory_order_relaxed);
  disparitySource_.store(static_cast<int>(source_), std::memory_order_relaxed);
  mapSwaps_.fetch_add(1, std::memory_order_relaxed);
  builderCv_.notify_one();
}

bool DisparityPlanner::planRecorded(FrameSet& raw, std::string* why) {
  const std::uint64_t k = raw.frames[0]->info.sequence;
  for (int c = 1; c < raw.cameras; ++c) {
    if (raw.frames[c]->info.sequence != k) {
      *why = "re-alignment: frame " + std::to_string(k) + " of camera 0 was paired with frame " +
             std::to_string(raw.frames[c]->info.sequence) + " of camera " + std::to_string(c) +
             "; the recorded sets are rows of the same number";
      return false;
    }
  }
  if (k >= options_.recordedSets.size()) {
    *why = "re-alignment: frame " + std::to_string(k) + " has no recorded set (" +
           std::to_string(options_.recordedSets.size()) + " recorded)";
    return false;
  }
  const RecordedSet& r = options_.recordedSets[k];
  raw.seq = r.seq;
  source_ = r.source;
  offsetPx_ = r.offsetPx;
  disparitySource_.store(static_cast<int>(r.source), std::memory_order_relaxed);
  if (current_->disparityPx == r.disparityPx) return true;
  // The builder queues maps for every change of the recorded disparity in set
  // order; sets arrive in that order, so the maps this one needs come next (or
  // after the maps of sets that were not delivered).
  for (;;) {
    const auto seen = recordedReady_.epoch();
    RecordedMaps next;
    if (recordedQueue_->tryPop(next)) {
      if (!next.maps) break;
      if (next.disparityPx != r.disparityPx) continue;
      current_ = std::move(next.maps);
      disparityPx_.store(r.disparityPx, std::memory_order_relaxed);
      mapSwaps_.fetch_add(1, std::memory_order_relaxed);
      return true;
    }
    if (recordedDone_.load(std::memory_order_acquire) && recordedQueue_->depth() == 0) break;
    recordedReady_.waitFor(seen, 100ms);
  }
  *why = "re-alignment: cannot build maps for the recorded disparity " +
         std::to_string(r.disparityPx) + " px of set " + std::to_string(r.seq);
  return false;
}

void DisparityPlanner::observe(const FrameSet& aligned, const SetPlan& plan) {
  if (trackers_.empty()) return;
  // A disparity from elsewhere (control socket, altitude): track on from there.
  const double px = plan.disparityPx();
  if (reseedsTrackers(plan.source) && (px != trackerBasePx_ || plan.source != trackerBaseSource_)) {
    for (auto& t : trackers_) t.reset(px);
    tRequested_.store(px, std::memory_order_relaxed);
  }
  trackerBasePx_ = px;
  trackerBaseSource_ = plan.source;
  track(aligned, plan);
}

void DisparityPlanner::track(const FrameSet& aligned, const SetPlan& plan) {
  const double inUse = plan.disparityPx();  // of the maps that made the set
  const cv::Rect& overlap = plan.maps->validOverlap;
  const std::int64_t ts = aligned.captureNs;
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
  if (request(px, DisparitySource::kTracked)) {
    tChanges_.fetch_add(1, std::memory_order_relaxed);
    tRequested_.store(px, std::memory_order_relaxed);
    swapPending_ = true;  // a later request replaces an earlier one not yet in use
    swapPendingPx_ = px;
    swapPendingTs_ = ts;
  }
}

Status DisparityPlanner::request(double disparityPx, DisparitySource source) {
  if (!(disparityPx > -1000.0 && disparityPx < 1000.0)) {
    return Status::error("disparity must be a finite number of pixels within +-1000");
  }
  if (!options_.recordedSets.empty()) {
    return Status::error("a re-alignment uses the recorded disparity of every set");
  }
  {
    std::lock_guard lock(builderMutex_);
    builderRequest_ = std::make_pair(disparityPx, source);
  }
  builderCv_.notify_one();
  return Status::ok();
}

void DisparityPlanner::builderLoop() {
  pthread_setname_np(pthread_self(), "alignd-maps");
  std::unique_lock lock(builderMutex_);
  if (!options_.recordedSets.empty()) buildRecorded(lock);
  for (;;) {
    builderCv_.wait_for(lock, 1s, [&] { return builderStop_ || builderRequest_.has_value(); });
    retired_.freeRetired();
    if (builderStop_) break;
    if (!builderRequest_) continue;
    const auto [px, source] = *builderRequest_;
    builderRequest_.reset();
    lock.unlock();
    auto maps = aligner_.buildMaps(px);
    if (Status s = prepare(*maps); !s) {
      // Cannot happen for maps create() accepted; keep the maps in use.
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

// Queues maps for every change of the recorded disparity, in set order, at
// most kRecordedAhead ahead of the align thread; maps of the last few
// disparities are reused rather than rebuilt.
void DisparityPlanner::buildRecorded(std::unique_lock<std::mutex>& lock) {
  lock.unlock();
  std::vector<RecordedMaps> cache;
  cache.reserve(kRecordedMapCache);
  double last = initialPx_;
  for (const RecordedSet& r : options_.recordedSets) {
    if (r.disparityPx == last) continue;
    last = r.disparityPx;
    RecordedMaps next{{}, r.disparityPx};
    for (const RecordedMaps& cached : cache) {
      if (cached.disparityPx == r.disparityPx) next.maps = cached.maps;
    }
    if (!next.maps) {
      std::unique_ptr<MapSet> built = aligner_.buildMaps(r.disparityPx);
      if (built && prepare(*built)) {
        next.maps = adopt(std::move(built));
        if (cache.size() == kRecordedMapCache) cache.erase(cache.begin());
        cache.push_back(next);
      }
    }
    const bool failed = !next.maps;
    if (recordedQueue_->push(std::move(next)) != SpscQueue<RecordedMaps>::PushResult::kPushed)
      break;
    if (failed) break;
    retired_.freeRetired();
  }
  recordedDone_.store(true, std::memory_order_release);
  recordedReady_.notify();
  cache.clear();
  lock.lock();
}

PlannerStats DisparityPlanner::stats() const {
  PlannerStats s;
  s.disparityPx = disparityPx_.load(std::memory_order_relaxed);
  s.disparitySource =
      static_cast<DisparitySource>(disparitySource_.load(std::memory_order_relaxed));
  s.mapSwaps = mapSwaps_.load(std::memory_order_relaxed);
  s.measurements = tMeasurements_.load(std::memory_order_relaxed);
  s.valid = tValid_.load(std::memory_order_relaxed);
  s.inliers = tInliers_.load(std::memory_order_relaxed);
  s.changes = tChanges_.load(std::memory_order_relaxed);
  s.filterReady = tReady_.load(std::memory_order_relaxed);
  s.filteredPx = tFiltered_.load(std::memory_order_relaxed);
  s.lastMeasuredPx = tMeasured_.load(std::memory_order_relaxed);
  s.lastGroundTiles = tGroundTiles_.load(std::memory_order_relaxed);
  s.requestedPx = tRequested_.load(std::memory_order_relaxed);
  s.swapLatencyMs = tSwapLatencyMs_.load(std::memory_order_relaxed);
  s.cost = trackerTime_.summary();
  return s;
}

}  // namespace alignd
