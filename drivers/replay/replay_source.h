#pragma once

#include <atomic>
#include <cstdint>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "drivers/frame_source.h"

namespace alignd {

struct ReplayOptions {
  int camera = 0;
  // A video file that OpenCV's FFmpeg backend reads (FFV1/MKV, AVI, MP4), or a
  // directory of images (PNG, TIFF, PGM; 8 or 16 bit mono), taken in name order.
  std::string path;
  // Optional per-frame timestamps: a CSV with a header row and a column
  // `timestamp_ns` (UTC nanoseconds), one row per frame. Empty: looks for
  // `<dir>/timestamps.csv` or `<video>.csv` beside the recording.
  std::string timestampsPath;
  // Pace: 0 = the recorded rate (timestamps, else the video's frame rate,
  // else 5 FPS); > 0 = this many frames per second.
  double rateFps = 0.0;
  // As fast as the pipeline takes frames (no pacing, no drops: the sink blocks).
  bool fast = false;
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
// Thread safety: as FrameSource. One capture thread reads, decodes into pool
// frames and paces.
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
  std::int64_t frameCount() const { return frameCount_; }

 private:
  struct Impl;
  void run(FrameSink* sink);

  ReplayOptions options_;
  std::unique_ptr<Impl> impl_;
  cv::Size size_;
  int type_ = -1;
  std::int64_t periodNs_ = 0;
  std::int64_t frameCount_ = -1;
  std::thread thread_;
  std::atomic<bool> stopRequested_{false};
  std::atomic<std::uint64_t> framesRead_{0};
  std::atomic<std::uint64_t> droppedNoBuffer_{0};
  std::atomic<std::uint64_t> readErrors_{0};
};

}  // namespace alignd
