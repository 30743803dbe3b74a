#pragma once

#include <atomic>
#include <cstdint>
#include <string>
#include <thread>
#include <vector>

#include "daemon/pipeline/frame_source.h"
#include "drivers/v4l2/pixel_unpack.h"

struct v4l2_buffer;

namespace alignd {

class TriggerLog;

struct V4l2Options {
  int camera = 0;
  // The device node: /dev/videoN or a stable /dev/v4l/by-path/... or by-id link.
  std::string device;
  // VIDIOC_S_INPUT before anything else when >= 0 (e.g. an HDMI input).
  int input = -1;
  // DV timings (HDMI/SDI inputs): an index into VIDIOC_ENUM_DV_TIMINGS when
  // >= 0, else the first enumerated timings of dvWidth x dvHeight (progressive)
  // whose rate is within 0.5 Hz of dvFps (any rate when dvFps is 0) when
  // dvWidth > 0. Neither: the device's current timings are kept.
  int dvTimingsIndex = -1;
  int dvWidth = 0;
  int dvHeight = 0;
  double dvFps = 0.0;
  // The pixel format asked with VIDIOC_S_FMT; the device must take it as is.
  PixelLayout pixelFormat = PixelLayout::kGrey;
  // Image size asked with VIDIOC_S_FMT; 0 x 0 = the device's current size
  // (which DV timings set). The device must take it as is.
  int width = 0;
  int height = 0;
  // mmap buffers requested from the driver at start() (it may grant more;
  // fewer than 2 is an error).
  int bufferCount = 4;
  // poll() timeout of the capture thread; each expiry is counted.
  int pollTimeoutMs = 1000;
  // Optional: label frames with the trigger pulse nearest to their device
  // timestamp (+ triggerOffsetNs: a start-of-exposure stamp and the pulse
  // differ by the camera's trigger delay). Borrowed: it must outlive the source.
  const TriggerLog* triggers = nullptr;
  std::int64_t triggerOffsetNs = 0;
  std::int64_t triggerToleranceNs = 5'000'000;
};

// A V4L2 video capture device (single-planar) streaming through mmap buffers.
//
// open() selects the input and DV timings, sets the format and learns the
// frame period; start() maps the buffers, queues them, starts streaming and
// the capture thread. The thread poll()s the device and an eventfd (written by
// stop()); per filled buffer it dequeues, copies the image (or its luma) into a
// pool frame, requeues the buffer at once and hands the frame on. Nothing on
// that path allocates or locks.
//
// Timestamps: the driver's buffer timestamp (V4L2_BUF_FLAG_TIMESTAMP_MONOTONIC)
// goes to deviceTimestampNs; timestampNs (UTC, for the files) is that plus the
// CLOCK_REALTIME - CLOCK_MONOTONIC offset measured at start(). A driver that
// only copies timestamps (or stamps none) gets the host receive time instead.
// captureNs is the CLOCK_MONOTONIC time of the trigger edge the frame was
// labelled with, else the driver's monotonic stamp, else the receive time. Which clock
// and which instant (start of exposure or end of frame) the driver stamped are
// counted per frame ("timestamp_monotonic", "timestamp_copy",
// "timestamp_unknown", "timestamp_start_of_exposure", "timestamp_end_of_frame")
// and given by timestampClock()/timestampSource() after the first frame.
//
// Counters: "frames" (delivered), "dropped_sequence_gap" (sequence numbers the
// driver skipped), "sequence_repeats" (a sequence number that did not advance),
// "incomplete" (V4L2_BUF_FLAG_ERROR or short buffers: counted, not delivered),
// "poll_timeouts", "dropped_no_buffer" (no free pool frame).
//
// A device that goes away while streaming (unplugged, driver unbound) or that
// stops the stream on an error ends the stream: the capture thread calls
// sink.endOfStream(reason, true) and returns; stop() then cleans up as usual.
//
// State machine and threads as FrameSource. The source owns the device fd,
// the mapped buffers and the capture thread; stop() unmaps and frees the
// buffers but keeps the device open so that start() may follow again.
class V4l2Source final : public FrameSource {
 public:
  explicit V4l2Source(V4l2Options options);
  ~V4l2Source() override;

  Status open() override;
  Status start(FrameSink& sink) override;
  void stop() override;

  std::string name() const override { return "v4l2:" + options_.device; }
  cv::Size frameSize() const override { return size_; }
  int frameType() const override { return cvTypeOf(options_.pixelFormat); }
  std::int64_t framePeriodNs() const override { return periodNs_; }
  SourceCounters counters() const override;

  // The driver's name and card (VIDIOC_QUERYCAP), after open().
  const std::string& driverName() const { return driver_; }
  const std::string& cardName() const { return card_; }
  std::uint32_t bytesPerLine() const { return bytesPerLine_; }
  // The mmap buffers the driver granted; 0 unless running.
  int bufferCountGranted() const { return static_cast<int>(buffers_.size()); }
  // "monotonic", "copy", "unknown", or "" before the first frame.
  std::string timestampClock() const;
  // "start_of_exposure", "end_of_frame", or "" before the first frame.
  std::string timestampSource() const;
  // CLOCK_REALTIME - CLOCK_MONOTONIC as measured at start().
  std::int64_t realtimeOffsetNs() const { return realtimeOffsetNs_; }

 private:
  struct Buffer {
    void* data = nullptr;
    std::size_t length = 0;
  };
  Status selectDvTimings();
  Status mapBuffers();
  void unmapBuffers();
  void run(FrameSink* sink);
  void handleBuffer(FrameSink& sink, const ::v4l2_buffer& buf);

  V4l2Options options_;
  int fd_ = -1;
  int stopFd_ = -1;
  bool running_ = false;
  std::string driver_;
  std::string card_;
  cv::Size size_;
  std::uint32_t bytesPerLine_ = 0;
  std::int64_t periodNs_ = 0;
  std::int64_t realtimeOffsetNs_ = 0;
  std::vector<Buffer> buffers_;
  std::thread thread_;

  // Capture thread only.
  bool haveSequence_ = false;
  std::uint32_t lastSequence_ = 0;

  std::atomic<std::uint32_t> lastFlags_{0};
  std::atomic<bool> sawFrame_{false};
  std::atomic<std::uint64_t> frames_{0};
  std::atomic<std::uint64_t> droppedSequenceGap_{0};
  std::atomic<std::uint64_t> sequenceRepeats_{0};
  std::atomic<std::uint64_t> incomplete_{0};
  std::atomic<std::uint64_t> pollTimeouts_{0};
  std::atomic<std::uint64_t> droppedNoBuffer_{0};
  std::atomic<std::uint64_t> tsMonotonic_{0};
  std::atomic<std::uint64_t> tsCopy_{0};
  std::atomic<std::uint64_t> tsUnknown_{0};
  std::atomic<std::uint64_t> tsStartOfExposure_{0};
  std::atomic<std::uint64_t> tsEndOfFrame_{0};
};

}  // namespace alignd
