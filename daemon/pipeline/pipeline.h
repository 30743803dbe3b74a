#pragma once

#include <array>
#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "daemon/align/disparity_tracker.h"
#include "daemon/align/quality.h"
#include "daemon/align/rig_aligner.h"
#include "daemon/core/frame_pool.h"
#include "daemon/core/frame_set.h"
#include "daemon/core/pose_lookup.h"
#include "daemon/core/set_item.h"
#include "daemon/core/spsc_queue.h"
#include "daemon/core/status.h"
#include "daemon/core/wakeup.h"
#include "daemon/faults/fault_injection.h"
#include "daemon/pipeline/capture_sink.h"
#include "daemon/pipeline/frame_pairer.h"
#include "daemon/pipeline/frame_source.h"
#include "daemon/pipeline/latency_window.h"
#include "daemon/pipeline/planner/disparity_planner.h"
#include "daemon/pipeline/set_quality.h"
#include "daemon/pipeline/stage_stats.h"
#include "daemon/storage/session_writer.h"

namespace alignd {

// How the frame path is built: pools, queues and their overflow policy,
// pairing, threads. Nothing here changes what a set becomes.
struct PipelinePlumbing {
  // Raw frames per camera in the pool (capture -> pairing -> align).
  std::size_t rawFramesPerCamera = 8;
  // Aligned frame sets in the pool (align -> write).
  std::size_t alignedSets = 4;
  // Depth of each queue between stages.
  std::size_t queueDepth = 4;
  // kDropNewest for live cameras (capture never stalls), kBlock for a replay
  // as fast as possible (nothing is dropped, the replay waits).
  OverflowPolicy overflow = OverflowPolicy::kDropNewest;
  // Threads of OpenCV's worker pool (cv::setNumThreads, process-wide: the
  // remaps, map building, the tracker). 1: every stage runs its work on its own
  // thread, which costs the least CPU per set and keeps the real-time placement
  // of the align thread in force (the pool's workers have none); 0: one worker
  // per core (OpenCV's default), a shorter align time for more CPU.
  int workerThreads = 1;
  // Pairing tolerance; 0 = a quarter of the sources' frame period (5 FPS if unknown).
  std::int64_t pairingToleranceNs = 0;
  // How long a frame waits for its partners (live mode); 0 = two frame periods.
  std::int64_t pairingMaxWaitNs = 0;
};

// How each set is aligned and measured.
struct AlignmentSettings {
  // The remap kernel behind every map: "fast" (SIMD, the same result as
  // cv::remap, see daemon/remap) or "opencv" (cv::remap itself).
  std::string remapper = "fast";
  // Disparity tracking (`disparity.mode: auto`): on every tracker.everyNFrames-th
  // set the quality thread measures the ground disparity of each other camera
  // against the reference from the aligned images and, when the filtered value
  // moves by more than tracker.thresholdPx, asks the map builder for new maps
  // (DisparitySource::kTracked). A disparity set over the control path restarts
  // the tracker from that value.
  bool trackDisparity = false;
  TrackerOptions tracker;
  // Per-set quality: SSIM of the reference against each other camera over the
  // valid overlap (the minimum over the cameras), on the quality thread; written
  // to the index and summarised for health. quality.enabled = false: none.
  QualityOptions quality;
};

// Re-alignment of a recorded session (`alignd replay --session`): one entry per
// set, in the order the sources deliver them (set k is frame k of every
// source). Set k keeps the recorded seq and is aligned with maps for exactly
// the recorded disparity, built ahead by the planner's map builder (the align
// thread waits for them: an offline run, no camera to stall). Empty: live
// disparity handling. Excludes AlignmentSettings::trackDisparity.
struct RealignmentMode {
  std::vector<RecordedSet> recordedSets;
};

struct PipelineOptions {
  PipelinePlumbing plumbing;
  AlignmentSettings alignment;
  RealignmentMode realignment;
  FaultInjection faults;  // the tests' (daemon/faults); none in service
};

// Why a run ended.
struct RunOutcome {
  bool sourceError = false;   // a source ended with an error (exit code 1)
  bool storageError = false;  // the session could not be written at all
  std::string message;        // the sources' end-of-stream reasons, joined
};

// A thread-safe copy of the counters for health and the end-of-run summary.
struct PipelineSnapshot {
  struct Camera {
    std::string source;
    std::uint64_t delivered = 0;        // frames handed to the pipeline by the source
    std::uint64_t droppedNoBuffer = 0;  // pool empty
    std::uint64_t droppedQueueFull = 0;
    std::uint64_t unmatched = 0;
    std::uint64_t notOk = 0;  // delivered with a status other than ok (never aligned)
    std::int64_t lastFrameMonoNs = 0;
    bool ended = false;
    SourceCounters sourceCounters;
    SourceDrops sourceDrops;  // what the source dropped itself, from sourceCounters
  };
  struct Queue {
    std::string name;
    QueueCounters counters;
  };
  std::vector<Camera> cameras;
  std::vector<Queue> queues;
  std::uint64_t setsPaired = 0;
  AlignStats align;
  // Per-set quality (QualityOptions): the rolling summary of the set scores.
  QualityStageStats quality;
  WriteStats write;
  bool recordingPaused = false;
  std::string sessionDir;
  std::string lastStorageError;
  // The disparity in use, its source, map swaps and camera 1's tracker.
  PlannerStats planner;
  bool tracking = false;  // disparity tracking (AlignmentSettings::trackDisparity)
  int trackEveryNFrames = 0;
  std::int64_t startedMonoNs = 0;
};

// The frame path: per-camera capture hand-off -> pairing -> align -> write.
//
//   source i --(SpscQueue, pool i)--> pairing thread --(SpscQueue<FrameSet>)-->
//   align thread --(SpscQueue<SetItem>, aligned pools)--> quality thread
//   --(SpscQueue<SetItem>)--> writer thread
//
// The quality thread scores each aligned set (SSIM) and runs the disparity
// tracker on it; it has a stage of its own because both cost several times
// the remaps (measured: see the run summary's "quality"/"tracker" cost lines)
// and would otherwise cap the align thread's rate.
//
// Frames come from fixed pools allocated in start() (one raw pool per camera,
// one aligned pool per camera); queues are bounded and each has an overflow
// policy and counters. In steady state nothing on this path allocates or locks.
// Every set travels as one SetItem (raw frames, aligned frames, plan, record).
// The DisparityPlanner decides each set's plan on the align thread and is fed
// the aligned sets on the quality thread; it builds new maps on a thread of its
// own, and a set keeps the maps of its plan however many swaps happen behind it.
// The writer writes each set's index row from its record.
//
// State machine: created -> start() -> running -> (a source ends, or stop())
// -> draining -> finished (wait() returns). Calls out of state return an error.
//
// Thread safety: start/wait/stop from the control (main) thread; snapshot()
// and the control calls (setDisparity, pauseRecording, newSession) from any
// thread. The pipeline owns the sources, pools, queues and threads; the
// RigAligner is borrowed and must outlive the pipeline.
class Pipeline {
 public:
  Pipeline(PipelineOptions options, std::vector<std::unique_ptr<FrameSource>> sources,
           const RigAligner& aligner, std::unique_ptr<MapSet> initialMaps,
           DisparitySource initialSource, StorageOptions storage);
  ~Pipeline();
  Pipeline(const Pipeline&) = delete;
  Pipeline& operator=(const Pipeline&) = delete;

  // Allocates the pools, opens the session, starts the stages and the
  // sources (already open()ed by the caller). Unwinds on failure.
  Status start();
  // Blocks until every source has ended (or stop() was called), then drains
  // the queues, closes the session and joins every thread.
  RunOutcome wait();
  // Asks the run to end (e.g. SIGINT): sources stop, queued frames are drained.
  void stop();

  // Control, from any thread. The maps are rebuilt off the frame path.
  Status setDisparity(double disparityPx, DisparitySource source);
  void pauseRecording(bool paused);
  void newSession();

  PipelineSnapshot snapshot() const;
  // Called on the writer thread with the directory of every session opened
  // after the first (`session new`), e.g. to record provenance there. Set
  // before start().
  void onSessionOpened(std::function<void(const std::string&)> callback) {
    sessionOpened_ = std::move(callback);
  }
  // Where each set's pose is looked up (once, at its capture time, on the
  // quality thread) into its record; null (the default): no pose. Borrowed: it
  // must outlive the pipeline. Set before start().
  void setPoseLookup(const PoseLookup* lookup) { poseLookup_ = lookup; }
  const RigAligner& aligner() const { return aligner_; }

 private:
  class PairingStage;
  class CurrentSession;

  void pairingLoop();
  void alignLoop();
  void alignSet(FrameSet& raw, std::array<Frame*, kMaxCameras>& out);
  bool planSet(FrameSet& raw, SetPlan& plan);
  bool acquireAligned(int cameras, std::array<Frame*, kMaxCameras>& out);
  void qualityLoop();
  void writerLoop();
  void writeSet(const SetItem& item);
  void switchSession();
  void onSourceEnded(int camera, const std::string& reason, bool error);
  // Hands `item` to the next stage, or counts it as not stored and returns its frames.
  void forward(SpscQueue<SetItem>& queue, SetItem&& item);
  void releaseAligned(const FrameSet& set);
  // The raw frames an aligned set keeps for storage.raw (none when raw.cameras == 0).
  void releaseRaw(const FrameSet& raw);
  // Ends the run with an error (outcome sourceError) from a stage thread.
  void failRun(const std::string& reason);
  Status allocateFramePath(cv::Size rawSize, int type);

  enum class State { kCreated, kRunning, kFinished };

  PipelineOptions options_;
  std::vector<std::unique_ptr<FrameSource>> sources_;
  const RigAligner& aligner_;
  StorageOptions storageOptions_;
  int cameras_;
  State state_ = State::kCreated;

  // Decides every set's plan; every SetItem's maps come from it, so it is
  // declared before (destroyed after) the queues and stages that hold them.
  std::unique_ptr<DisparityPlanner> planner_;
  std::unique_ptr<MapSet> initialMaps_;  // until start() gives them to the planner
  DisparitySource initialSource_;
  double initialDisparityPx_ = 0.0;
  PairingOptions pairing_;  // from the sources' frame period, in start()

  // Pools and queues (sized in start()).
  std::vector<std::unique_ptr<FramePool>> rawPools_;
  std::vector<std::unique_ptr<FramePool>> alignedPools_;
  std::vector<std::unique_ptr<SpscQueue<Frame*>>> captureQueues_;
  std::unique_ptr<SpscQueue<FrameSet>> pairQueue_;
  std::unique_ptr<SpscQueue<SetItem>> qualityQueue_;
  std::unique_ptr<SpscQueue<SetItem>> writeQueue_;
  std::vector<std::unique_ptr<CaptureSink>> sinks_;
  Wakeup pairingWake_;
  Wakeup alignWake_;
  Wakeup qualityWake_;
  Wakeup writerWake_;
  Wakeup alignedFreed_;  // an aligned frame went back to its pool

  // Storage (writer thread only, except the atomics).
  std::unique_ptr<SessionWriter> session_;
  // What writeSet() writes to: the current session behind the faults injected.
  std::unique_ptr<SetWriter> setWriter_;
  std::atomic<bool> paused_{false};
  std::atomic<bool> newSessionRequested_{false};
  mutable std::mutex sessionInfoMutex_;  // guards sessionDir_/lastStorageError_ (control path)
  std::string sessionDir_;
  std::string lastStorageError_;
  std::function<void(const std::string&)> sessionOpened_;
  std::uint64_t errorsSinceLog_ = 0;  // failed sets since the last error line
  std::int64_t lastErrorLogNs_ = 0;

  // Stage lifecycle.
  std::atomic<bool> stopRequested_{false};
  std::atomic<bool> sourcesStopped_{false};  // every source's capture thread has ended
  std::atomic<int> sourcesEnded_{0};
  std::atomic<bool> pairingDone_{false};
  std::atomic<bool> alignDone_{false};
  std::atomic<bool> qualityDone_{false};
  std::mutex endMutex_;
  std::condition_variable endCv_;
  RunOutcome outcome_;
  std::thread pairingThread_, alignThread_, qualityThread_, writerThread_;

  // Statistics, one struct per stage (stage_stats.h).
  RelaxedValue<std::uint64_t> setsPaired_;
  AlignStats alignStats_;
  WriteStats writeStats_;

  std::unique_ptr<SetQuality> quality_;     // the quality thread's scores (sized in start())
  const PoseLookup* poseLookup_ = nullptr;  // borrowed; read by the quality thread
  std::int64_t startedMonoNs_ = 0;
};

}  // namespace alignd
