#pragma once

#include <cstdint>
#include <map>
#include <string>

#include <opencv2/core.hpp>

#include "daemon/core/frame.h"
#include "daemon/core/status.h"

// The camera interface the pipeline consumes. It lives with its consumer: the
// drivers (drivers/replay, aravis, v4l2) implement it, the pipeline never
// names one of them, and only the executable's composition (daemon/app)
// creates concrete sources.

namespace alignd {

// The pipeline's side of one camera's hand-off, given to a source by start().
// The source's capture thread calls it; nothing else may.
class FrameSink {
 public:
  virtual ~FrameSink() = default;
  // A free pool frame of the source's size and type, or nullptr when none is
  // free (the source then counts a drop and skips the image). In backpressure
  // mode (replay as fast as possible) this waits for a frame instead, and
  // returns nullptr only when the pipeline is stopping.
  virtual Frame* acquire() = 0;
  // Hands a filled frame (info and image) to the pipeline; transfers it.
  virtual void deliver(Frame* frame) = 0;
  // Returns an acquired frame unused (e.g. a read that failed).
  virtual void discard(Frame* frame) = 0;
  // The source has no more frames. `error` false: a normal end (end of a
  // recording); true: a failure, named in `reason`. Called at most once.
  virtual void endOfStream(const std::string& reason, bool error) = 0;
};

// Counters a source keeps for health; keys are stable names ("frames",
// "dropped_no_buffer", "incomplete", ...), values counts.
using SourceCounters = std::map<std::string, std::uint64_t>;

// A camera: Aravis, V4L2 or replay, behind one interface.
//
// State machine: created -> open() -> opened -> start() -> running -> stop() ->
// stopped. Calls out of order return an error (start before open) or do
// nothing (stop twice).
//
// Thread safety: open/start/stop/frameSize/name from the control thread;
// counters() from any thread. The source owns its capture thread and joins it
// in stop(); the FrameSink passed to start() is borrowed until stop() returns.
class FrameSource {
 public:
  virtual ~FrameSource() = default;

  // Opens the device or file and learns the image size and type. Errors name
  // the source and the reason.
  virtual Status open() = 0;
  virtual Status start(FrameSink& sink) = 0;
  virtual void stop() = 0;

  virtual std::string name() const = 0;    // e.g. "replay:/data/cam0.mkv"
  virtual cv::Size frameSize() const = 0;  // valid after open()
  virtual int frameType() const = 0;       // CV_8UC1 or CV_16UC1, after open()
  // Nominal frame period in ns, 0 when unknown (used for the pairing tolerance).
  virtual std::int64_t framePeriodNs() const = 0;
  virtual SourceCounters counters() const = 0;
};

}  // namespace alignd
