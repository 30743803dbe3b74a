#pragma once

#include <array>
#include <cstddef>
#include <cstdint>

namespace alignd {

// Decides which software-trigger firing a frame answers (one camera).
//
// The caller offers the firings sent to the camera that no earlier frame
// answered and that were sent before the frame's leader packet arrived
// (causality), oldest first. The matcher picks one:
//
// 1. The first frame of a stream (or after reset()) answers the first of them.
// 2. Later frames answer the firing whose time since the previously answered
//    firing is closest to the camera's time since the previous frame, so one
//    ignored trigger or one frame lost whole costs that frame only.
// 3. Both rules keep whatever offset they start from: a stream whose first
//    firings were never answered (a camera not ready yet, frames lost before
//    the first one arrived) would stay behind the rig's other cameras by that
//    many firings for the rest of the flight, and none of its frames would
//    pair. So the matcher also estimates when each frame left the camera in
//    host time, from the camera's own timestamp and the smallest
//    leader-minus-camera-time gap of the last kOffsetWindow frames (receive
//    delays only ever add to that gap, so the smallest one is the least
//    delayed frame's); the frame answered the latest firing sent before that
//    moment. When rule 2 keeps choosing an older firing than this for
//    kLagFrames frames in a row, and the window holds at least kMinWindow
//    frames, the matcher takes the estimate (a re-anchor).
//
// Rule 3 assumes what a software trigger at the payload's frame rates gives:
// a frame leaves the camera (exposure and readout) before the next firing is
// sent. It only ever moves the match to a later firing, and a receive delay
// moves its estimate only when every frame of the window was received late.
//
// Times: sentNs and leaderNs on one host clock, deviceNs on the camera's
// (0 when it gives none: rules 2 and 3 are then skipped).
//
// Not thread safe: one capture thread. Allocates nothing.
class TriggerMatcher {
 public:
  static constexpr int kLagFrames = 5;
  static constexpr std::size_t kOffsetWindow = 128;
  static constexpr std::size_t kMinWindow = 10;

  struct Choice {
    std::size_t index = 0;    // into the firings offered
    bool reanchored = false;  // rule 3 overrode rule 2 for this frame
  };

  // sentNs[0..count): the offered firings' send times, oldest first; count >= 1.
  Choice choose(const std::int64_t* sentNs, std::size_t count, std::int64_t leaderNs,
                std::int64_t deviceNs);

  // A new stream, or the camera's clock jumped: camera time no longer relates
  // to what came before.
  void reset();

  std::uint64_t reanchors() const { return reanchors_; }

 private:
  std::int64_t smallestGap(std::int64_t gap);

  bool anchored_ = false;
  std::int64_t lastSentNs_ = 0;
  std::int64_t lastDeviceNs_ = 0;
  int lagStreak_ = 0;
  std::array<std::int64_t, kOffsetWindow> gaps_{};
  std::size_t gapCount_ = 0;
  std::size_t gapNext_ = 0;
  std::uint64_t reanchors_ = 0;
};

}  // namespace alignd
