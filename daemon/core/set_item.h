#pragma once

#include <cstdint>
#include <limits>

#include "daemon/core/frame_set.h"
#include "daemon/core/shared_ref.h"

namespace alignd {

struct MapSet;  // daemon/align/rig_aligner.h

// How one set is aligned, decided once by the disparity planner before its
// remaps and carried with the set to the writer.
struct SetPlan {
  // The maps to use. Shared: a set keeps its maps while newer ones are swapped
  // in; the last reference is freed by the planner's builder thread, never by
  // a frame-path thread.
  SharedRef<const MapSet> maps;
  double mapsDisparityPx = 0.0;  // the disparity the maps were built for
  // Applied on top of the maps by the remap kernel (the maps' derivative with
  // respect to the disparity, daemon/remap/remap_offset.h): a constant for now
  // (0: the maps are used as they are, bit for bit), a plane and a per-pixel
  // field later. Within maps->offsetRangePx of the maps' disparity.
  double offsetPx = 0.0;
  DisparitySource source = DisparitySource::kFixed;  // where the disparity came from

  double disparityPx() const { return mapsDisparityPx + offsetPx; }
};

// Where the vehicle was when a set was captured, looked up once per set in the
// telemetry's pose history. Each part is NaN when unknown (no telemetry, or no
// sample of that kind).
struct SetPose {
  static constexpr double kUnknown = std::numeric_limits<double>::quiet_NaN();
  double latDeg = kUnknown;   // WGS 84
  double lonDeg = kUnknown;   // WGS 84
  double altMslM = kUnknown;  // above mean sea level
  double altAglM = kUnknown;  // above the ground below
  double rollDeg = kUnknown;  // the vehicle's attitude (ATTITUDE), not the camera's
  double pitchDeg = kUnknown;
  double yawDeg = kUnknown;          // 0 = north, clockwise
  double telemetryAgeMs = kUnknown;  // the capture time minus the newest sample used

  bool hasPosition() const { return latDeg == latDeg && lonDeg == lonDeg; }
  bool hasAttitude() const {
    return rollDeg == rollDeg && pitchDeg == pitchDeg && yawDeg == yawDeg;
  }
};

// The UTC time of a set's capture (nanoseconds since the UNIX epoch), what its
// frame files' EXIF times say: the reference camera's frame time (the pairing
// clock, FrameInfo::timestampNs). The one place that decides it.
inline std::int64_t setCaptureUtcNs(const FrameSet& set) {
  return set.cameras > 0 && set.frames[0] != nullptr ? set.frames[0]->info.timestampNs : 0;
}

// What is known about a set once it is aligned and measured; the index row and
// the frame files' metadata are written from it.
struct SetRecord {
  // The set's capture time on the capture clock (FrameSet::captureNs):
  // CLOCK_MONOTONIC live, the recording's clock in a replay. What is looked up
  // at the set's time (the pose) is looked up at this one.
  std::int64_t captureNs = 0;
  double disparityPx = 0.0;      // the disparity the set was aligned with (maps + offset)
  double mapsDisparityPx = 0.0;  // the maps' disparity (SetPlan::mapsDisparityPx)
  double offsetPx = 0.0;         // the offset applied on top (SetPlan::offsetPx)
  DisparitySource disparitySource = DisparitySource::kFixed;
  std::int64_t alignNs = 0;                                // time in the remaps
  double ssim = std::numeric_limits<double>::quiet_NaN();  // NaN: not measured
  bool lowQuality = false;                                 // ssim below the threshold
  std::int64_t captureUtcNs = 0;  // 0: not set (the writer then takes setCaptureUtcNs())
  SetPose pose;
};

// One frame set as it travels from pairing to the writer: the frames it was
// captured as, the frames it was aligned into, its plan and its record.
//
// Ownership: the frames are borrowed from their pools (whoever consumes the
// item last returns them); `raw` is empty (cameras == 0) once its frames went
// back, i.e. unless storage.raw keeps them for the writer.
struct SetItem {
  FrameSet raw;
  FrameSet aligned;
  SetPlan plan;
  SetRecord record;
};

}  // namespace alignd
