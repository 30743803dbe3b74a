#pragma once

#include <array>
#include <cstdint>

#include "daemon/core/frame.h"

namespace alignd {

// Where the disparity in use came from (recorded per frame set in the index).
enum class DisparitySource : std::uint8_t {
  kFixed,     // a pixel value from the config or the command line
  kAltitude,  // f·B/Z from an altitude above ground
  kControl,   // set at run time over the control socket
  kTracked,   // measured from the images
};

const char* toString(DisparitySource source);

// One synchronised set of frames, one per camera, as it travels from pairing to
// alignment to storage. Frames are borrowed from their pools: whoever consumes
// the set last returns them.
struct FrameSet {
  std::uint64_t seq = 0;  // set number within the run, from 0
  int cameras = 0;
  std::array<Frame*, kMaxCameras> frames{};  // raw (pairing -> align) or aligned (align -> write)
  double disparityPx = 0.0;
  DisparitySource disparitySource = DisparitySource::kFixed;
  std::int64_t alignNs = 0;  // time spent in the remaps of this set
  // The set's capture time (FrameInfo::captureNs): the reference camera's,
  // within the pairing tolerance of every frame's when paired by time, the
  // same trigger's when paired by trigger id.
  std::int64_t captureNs = 0;
  // CLOCK_MONOTONIC of the host's receipt of the set's first frame: where the
  // latency figures start (a replay's capture clock is the recording's).
  std::int64_t firstReceiptMonoNs = 0;
};

}  // namespace alignd
