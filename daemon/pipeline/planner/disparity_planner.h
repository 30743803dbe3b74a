#pragma once

#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include <opencv2/core.hpp>

#include "daemon/align/disparity_tracker.h"
#include "daemon/align/rig_aligner.h"
#include "daemon/core/set_item.h"
#include "daemon/core/spsc_queue.h"
#include "daemon/core/status.h"
#include "daemon/core/wakeup.h"
#include "daemon/pipeline/latency_window.h"

namespace alignd {

// One set of a recorded session (`alignd replay --session`): its recorded seq
// and the exact disparity it was aligned with, as the maps' disparity and the
// offset on top (a session recorded before offsets: the whole disparity in
// the maps, offset 0), and its source.
struct RecordedSet {
  std::uint64_t seq = 0;
  double disparityPx = 0.0;  // the maps'
  DisparitySource source = DisparitySource::kFixed;
  double offsetPx = 0.0;
};

struct PlannerOptions {
  // The remap kernel every map is prepared for (AlignmentSettings::remapper).
  std::string remapper = "fast";
  // `disparity.mode: auto`: measure every tracker.everyNFrames-th set and ask
  // for new maps when the filtered value moves by more than tracker.thresholdPx.
  bool trackDisparity = false;
  TrackerOptions tracker;
  // Re-alignment: set k is aligned with maps for exactly recordedSets[k]'s
  // disparity. Excludes trackDisparity.
  std::vector<RecordedSet> recordedSets;
};

// What the planner shows to health and the run summary.
struct PlannerStats {
  double disparityPx = 0.0;  // of the maps in use
  DisparitySource disparitySource = DisparitySource::kFixed;
  std::uint64_t mapSwaps = 0;
  // Disparity tracking; figures of camera 1's tracker.
  std::uint64_t measurements = 0;  // update() calls (per camera pair)
  std::uint64_t valid = 0;         // measurements with enough ground tiles
  std::uint64_t inliers = 0;       // valid and kept by the time filter
  std::uint64_t changes = 0;       // new disparities asked of the map builder
  bool filterReady = false;
  double filteredPx = 0.0;
  double lastMeasuredPx = 0.0;
  int lastGroundTiles = 0;
  double requestedPx = 0.0;
  double swapLatencyMs = -1.0;  // measured set -> first set aligned with its maps; -1: none yet
  LatencyWindow::Summary cost;  // quality-thread time per measured set
};

// Decides every set's plan: which maps, which disparity on top of them, and
// where that disparity came from. It owns what decides the disparity — the
// trackers and their filter, the control requests, the recorded sets of a
// re-alignment — and the map builder thread that turns a decision into maps,
// so that no stage builds maps or reaches into another stage's state.
//
// Who wins (policy()): the most recent request of any source is built and
// used, whether it came over the control socket, from an altitude, or from the
// trackers; a set aligned with a disparity that did not come from the trackers
// re-seeds the trackers from it, so tracking goes on from what was set. A
// re-alignment uses the recorded disparity of each set and nothing else.
//
// Threads (see the pipeline's diagram):
//   plan()     align thread, once per set before its remaps: never builds,
//              allocates or locks (a re-alignment waits for its builder on a
//              futex: an offline run, no camera to stall);
//   observe()  quality thread, once per aligned set: feeds the trackers, which
//              may request new maps;
//   request(), stats()  any thread;
//   start()/stop()      the control thread.
// Maps are built and freed on the builder thread only: the last reference a
// set drops retires its maps to the builder (SetPlan::maps).
//
// State machine: create() -> start() -> running -> stop() -> stopped.
class DisparityPlanner {
 public:
  // `initial`: the maps at the start value (prepared here for the remapper);
  // `alignedSize`/`type`: the aligned images the trackers measure.
  static Result<std::unique_ptr<DisparityPlanner>> create(PlannerOptions options,
                                                          const RigAligner& aligner,
                                                          std::unique_ptr<MapSet> initial,
                                                          DisparitySource initialSource,
                                                          cv::Size alignedSize, int type);
  ~DisparityPlanner();
  DisparityPlanner(const DisparityPlanner&) = delete;
  DisparityPlanner& operator=(const DisparityPlanner&) = delete;

  void start();
  // Joins the builder thread (after the frame path's threads ended).
  void stop();

  // Align thread. Fills `plan` for `raw` (a re-alignment also gives `raw` its
  // recorded seq). False: the set cannot be aligned as planned; `*why` says
  // why and the run is to fail.
  bool plan(FrameSet& raw, SetPlan& plan, std::string* why);
  // Quality thread: one aligned set with the plan that made it.
  void observe(const FrameSet& aligned, const SetPlan& plan);
  // Any thread: maps for a new disparity, built off the frame path.
  Status request(double disparityPx, DisparitySource source);

  PlannerStats stats() const;
  // Does a disparity from this source re-seed the trackers? (The policy above.)
  static bool reseedsTrackers(DisparitySource source) {
    return source != DisparitySource::kTracked;
  }

 private:
  DisparityPlanner(PlannerOptions options, const RigAligner& aligner, int type);
  Status prepare(MapSet& maps) const;
  SharedRef<const MapSet> adopt(std::unique_ptr<MapSet> maps);
  void swapInLive();
  bool planRecorded(FrameSet& raw, std::string* why);
  void track(const FrameSet& aligned, const SetPlan& plan);
  void builderLoop();
  void buildRecorded(std::unique_lock<std::mutex>& lock);

  PlannerOptions options_;
  const RigAligner& aligner_;
  const int type_;
  double initialPx_ = 0.0;  // the start value's disparity

  // Freed on the builder thread (declared first: destroyed last, after every
  // reference the planner holds).
  RetireList retired_;

  // The maps in use (align thread once running).
  SharedRef<const MapSet> current_;
  std::atomic<MapSet*> mailbox_{nullptr};             // builder -> align (one slot)
  std::atomic<int> pendingSource_{0};                 // source of the maps in the mailbox
  DisparitySource source_ = DisparitySource::kFixed;  // align thread
  double offsetPx_ = 0.0;                             // align thread: on top of current_

  // Re-alignment: maps for the recorded disparities in the order the sets
  // need them, built ahead by the builder (which keeps the last few it built).
  struct RecordedMaps {
    SharedRef<const MapSet> maps;  // empty: could not be built
    double disparityPx = 0.0;
  };
  static constexpr std::size_t kRecordedAhead = 2;
  static constexpr std::size_t kRecordedMapCache = 3;
  std::unique_ptr<SpscQueue<RecordedMaps>> recordedQueue_;
  Wakeup recordedReady_;
  std::atomic<bool> recordedDone_{false};  // the builder has queued every change

  // Builder requests (control path, not the frame path: a mutex is fine).
  std::mutex builderMutex_;
  std::condition_variable builderCv_;
  std::optional<std::pair<double, DisparitySource>> builderRequest_;
  bool builderStop_ = false;
  std::thread builderThread_;

  // Trackers (quality thread only, except the atomics read by stats()).
  std::vector<DisparityTracker> trackers_;  // one per other camera
  double trackerBasePx_ = 0.0;              // disparity of the last set the trackers saw
  DisparitySource trackerBaseSource_ = DisparitySource::kFixed;
  // The tracked request whose maps have not been seen in a set yet: its
  // disparity and the timestamp of the set it measured.
  bool swapPending_ = false;
  double swapPendingPx_ = 0.0;
  std::int64_t swapPendingTs_ = 0;
  LatencyWindow trackerTime_;

  std::atomic<double> disparityPx_{0.0};
  std::atomic<int> disparitySource_{0};
  std::atomic<std::uint64_t> mapSwaps_{0};
  std::atomic<std::uint64_t> tMeasurements_{0}, tValid_{0}, tInliers_{0}, tChanges_{0};
  std::atomic<bool> tReady_{false};
  std::atomic<double> tFiltered_{0.0}, tMeasured_{0.0}, tRequested_{0.0};
  std::atomic<double> tSwapLatencyMs_{-1.0};
  std::atomic<int> tGroundTiles_{0};
};

}  // namespace alignd
