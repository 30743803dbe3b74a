#pragma once

#include <atomic>
#include <cstdint>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "daemon/core/wakeup.h"
#include "daemon/pipeline/frame_source.h"

namespace alignd {

struct ReplayOptions {
  int camera = 0;
  // A video file that OpenCV's FFmpeg backend reads (FFV1/MKV, AVI, MP4), or a
  // directory of images (PNG, TIFF, PGM/PPM; 8 or 16 bit; colour is converted to
  // mono). Images are taken in byte-wise lexicographic order of their file names
  // ("10.png" comes before "2.png"): name them with zero-padded numbers
  // (000000.png, 000001.png, ...). Hidden files and other extensions are ignored.
  // A video always yields 8-bit mono (OpenCV 4.6's FFmpeg backend decodes to 8-bit
  // BGR; the luma is taken from it): keep 16-bit recordings as image directories.
  // Binary PGM is read by the source itself; videos and every other image format
  // are decoded by the replay decoder module (replay_decoder.h), loaded on the
  // first such input: without it they fail with an error naming its path.
  std::string path;
  // Optional per-frame timestamps: a CSV with a header row and a column
  // `timestamp_ns` (UTC nanoseconds), one row per frame. Empty: looks for
  // `<dir>/timestamps.csv` or `<video>.csv` beside the recording.
  std::string timestampsPath;
  // Explicit image files in play order (e.g. the raw frames a session's index
  // names); when not empty they replace listing `path`, which then only names
  // the recording in messages.
  std::vector<std::string> files;
  // Per-frame timestamps (UTC ns, one per frame, non-decreasing); when not empty
  // they replace timestampsPath and the default CSV.
  std::vector<std::int64_t> timestamps;
  // Pace: 0 = the recorded rate (timestamps, else the video's frame rate,
  // else 5 FPS); > 0 = this many frames per second.
  double rateFps = 0.0;
  // As fast as the pipeline takes frames (no pacing, no drops: the sink blocks).
  bool fast = false;
  // Plays the recording this many times in a row (>= 1), e.g. for a soak run
  // longer than the recording. Timestamps stay monotonic: loop k adds
  // k * (recorded span + one period) to the recorded ones; sequence numbers
  // run on across loops.
  int loops = 1;
  // Timestamp of frame 0 when the recording has none (UTC ns); frames follow at
  // the nominal period. 0 = the time of open(). Give every camera of a rig the
  // same value so that their timestamps compare.
  std::int64_t epochRealtimeNs = 0;
};

// Replays a recorded camera stream as a live source: the same pipeline runs for
// a recorded flight as for cameras.
//
// A recording that ends is a normal end of stream; a frame that cannot be read
// before the recorded end (truncated video, corrupt image), or whose size or
// depth differs from the first, ends the stream with error=true and a message
// naming the file and the frame.
//
// Pacing: the capture thread reads and decodes frame i ahead of time, sleeps on
// CLOCK_MONOTONIC with absolute deadlines (no drift) until start + (t_i - t_0)
// (recorded timestamps) or start + i * period, then takes a pool frame, converts
// into it and delivers it. stop() wakes it mid-sleep.
// In fast mode nothing sleeps and the sink's acquire() provides backpressure.
//
// endOfStream() is called at most once: at the end of the recording (error
// false), on a read error (true), or when a fast-mode sink stops handing out
// frames while stop() was not called. After stop() the thread ends without it.
//
// Thread safety: as FrameSource (open/start/stop/name/frame* from the control
// thread, counters() from any thread). The source owns its capture thread and
// the decoder; the sink is borrowed from start() until stop() returns.
class ReplaySource final : public FrameSource {
 public:
  explicit ReplaySource(ReplayOptions options);
  ~ReplaySource() override;

  Status open() override;
  Status start(FrameSink& sink) override;
  void stop() override;

  std::string name() const override;
  cv::Size frameSize() const override { return size_; }
  int frameType() const override { return type_; }
  std::int64_t framePeriodNs() const override { return periodNs_; }
  SourceCounters counters() const override;

  // Number of frames in the recording when known (image count, video frame count).
  // -1 when the video does not say.
  std::int64_t frameCount() const { return frameCount_; }

 private:
  struct Impl;
  enum class State : std::uint8_t { kCreated, kOpened, kRunning, kStopped };
  void run(FrameSink* sink);
  // Sleeps until `deadlineMonoNs`; false when stop() was requested meanwhile.
  bool sleepUntil(std::int64_t deadlineMonoNs) const;

  ReplayOptions options_;
  std::unique_ptr<Impl> impl_;
  cv::Size size_;
  int type_ = -1;
  std::int64_t periodNs_ = 0;
  std::int64_t frameCount_ = -1;
  State state_ = State::kCreated;
  std::thread thread_;
  std::atomic<bool> stopRequested_{false};
  // stop() wakes a paced capture thread from its sleep (one wake-up per frame
  // instead of polling the flag).
  mutable Wakeup stopWake_;
  std::atomic<std::uint64_t> framesRead_{0};
  std::atomic<std::uint64_t> droppedNoBuffer_{0};
  std::atomic<std::uint64_t> readErrors_{0};
};

}  // namespace alignd
