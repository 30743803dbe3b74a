#pragma once

#include <cstdint>

#include <opencv2/core/mat.hpp>

namespace alignd {

// The most cameras one frame set can hold (a reference plus up to seven others).
inline constexpr int kMaxCameras = 8;

// What became of a frame. A frame that is not kOk is counted and never aligned.
enum class FrameStatus : std::uint8_t {
  kOk,          // complete image
  kIncomplete,  // the device delivered part of it (missing packets, short read)
  kTimeout,     // the device gave up waiting for it
  kDropped,     // no buffer or no queue space; the image content is undefined
};

const char* toString(FrameStatus status);

// Everything known about one captured image, filled by the source.
struct FrameInfo {
  int camera = 0;                      // index in the rig; 0 is the reference
  std::uint64_t sequence = 0;          // device frame id, else the source's own count
  std::int64_t deviceTimestampNs = 0;  // the device's clock (its own epoch)
  std::int64_t hostMonotonicNs = 0;    // CLOCK_MONOTONIC when the host received it
  std::int64_t hostRealtimeNs = 0;     // CLOCK_REALTIME when the host received it
  // The capture clock, one for every camera of the rig: when the image was
  // taken, in ns. Live cameras: CLOCK_MONOTONIC of the trigger edge where
  // there is one (the GPIO edge, the software trigger's firing), else of the
  // driver's own monotonic stamp, else of the host's receipt. A replay: the
  // recorded time (the recording's clock stands in for the flight's host
  // clock). Pairing, the disparity tracker and the pose lookup use it; it
  // never steps with the wall clock.
  std::int64_t captureNs = 0;
  // UTC for the files: nanoseconds since the Unix epoch (recorded timestamps in
  // replay, host receive time or offset-corrected device time for live
  // cameras). The index records it; nothing on the frame path compares it.
  std::int64_t timestampNs = 0;
  std::int64_t triggerId = -1;  // trigger pulse id where the source knows it, else -1
  FrameStatus status = FrameStatus::kOk;
};

// A pooled image and its metadata. `image` is a header over memory owned by the
// FramePool; stages write into it and never reallocate it.
struct Frame {
  FrameInfo info;
  cv::Mat image;
};

}  // namespace alignd
