#pragma once

#include <array>
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <memory>
#include <mutex>
#include <string>
#include <string_view>
#include <thread>

#include "daemon/core/clock_jump.h"
#include "daemon/core/status.h"
#include "daemon/pipeline/frame_source.h"
#include "drivers/aravis/software_trigger_group.h"
#include "drivers/aravis/trigger_matcher.h"

namespace alignd {

enum class AravisTriggerMode {
  kFreeRun,   // the camera runs at frame_rate on its own clock
  kSoftware,  // a SoftwareTriggerGroup sends TriggerSoftware to the rig together
  kHardware,  // a line of the camera (TriggerSource) starts each frame
};

// "free_run", "software", "hardware"; anything else is an error naming the value.
Result<AravisTriggerMode> parseAravisTriggerMode(std::string_view text);
const char* toString(AravisTriggerMode mode);

struct AravisOptions {
  int camera = 0;  // index in the rig, copied to FrameInfo::camera
  // Which device. `address` (IPv4, e.g. "192.168.10.11") opens the camera
  // directly, without discovery (discovery does not reach cameras on loopback
  // or behind routers). Else `deviceId` (Aravis id, e.g. "Basler-21234567"),
  // else `serial`, found by discovery. With an address and a serial, the serial
  // is checked after opening, so that swapped IP settings are an error instead
  // of swapped cameras.
  std::string address;
  std::string serial;
  std::string deviceId;
  // Mono8 (CV_8UC1); Mono10, Mono12, Mono16 (unpacked, kept as CV_16UC1).
  std::string pixelFormat = "Mono8";
  // Region of interest; width/height 0 = the largest the sensor allows from x/y.
  int x = 0;
  int y = 0;
  int width = 0;
  int height = 0;
  double exposureUs = 0.0;  // 0 = leave the camera's setting
  double gain = -1.0;       // < 0 = leave the camera's setting
  double frameRate = 0.0;   // free run and hardware: the camera's rate; 0 = leave it
  AravisTriggerMode triggerMode = AravisTriggerMode::kFreeRun;
  // Hardware trigger only.
  std::string triggerSource = "Line1";
  std::string triggerActivation = "RisingEdge";
  // Software trigger only: the rig's group, shared by its cameras.
  std::shared_ptr<SoftwareTriggerGroup> triggerGroup;
  int nBuffers = 8;  // stream buffers allocated at (re)connection
  // GigE Vision: ask the camera to resend lost packets (Aravis' default). Off,
  // a frame that lost a packet is dropped as missing packets at once.
  bool packetResend = true;
  // The camera's clock is watched against the host's (ClockJumpDetector): a
  // frame whose camera timestamp advanced more than this more (or less) than
  // the host's receive time did is a clock jump, counted and logged, and the
  // software-trigger matcher stops using camera time across it. Pairing never
  // uses a camera's clock. 0: not watched.
  std::chrono::milliseconds clockJumpThreshold{500};
  // Reconnection back-off: first wait, doubled after each failed attempt up to max.
  std::chrono::milliseconds reconnectInitial{500};
  std::chrono::milliseconds reconnectMax{5000};
};

// A GigE Vision (or USB3 Vision) camera read through Aravis 0.8.
//
// Data path: Aravis' stream thread assembles packets into the source's
// pre-allocated buffers; the source's capture thread pops them
// (arv_stream_timeout_pop_buffer, so no GMainLoop is needed), copies a complete
// image into a pool frame (one memcpy), stamps it and delivers it, then pushes
// the buffer back. A buffer that is not ARV_BUFFER_STATUS_SUCCESS (missing
// packets, timeout, size mismatch, aborted, ...) is counted by status and
// pushed back, never delivered.
//
// Timestamps: each GigE camera has its own clock with its own epoch, so camera
// clocks are never compared. FrameInfo::captureNs (the capture clock) is the
// CLOCK_MONOTONIC time at which the software trigger the frame answers was
// sent, else at which Aravis received the image's leader packet
// (arv_buffer_get_system_timestamp, CLOCK_REALTIME with microsecond
// resolution, taken onto CLOCK_MONOTONIC by the two clocks' difference at pop),
// falling back to the pop time. timestampNs (UTC, for the files) is that
// receipt on CLOCK_REALTIME. deviceTimestampNs is the camera's own timestamp;
// hostMonotonicNs/hostRealtimeNs are taken at pop.
// FrameInfo::sequence is the device frame id, unwrapped across the 16-bit wrap
// of GVSP block ids (65535 is followed by 1) and restarted after a reconnection.
//
// Trigger ids (software trigger): the source keeps, per camera, the ids of the
// firings sent to it and the host time (CLOCK_MONOTONIC) just before each was
// sent. A frame answers a firing sent before its leader packet arrived
// (causality) that no earlier frame answered; TriggerMatcher (see there)
// chooses which: the first such firing for a stream's first frame, then the
// one the camera's own clock points to, so one ignored trigger costs one frame,
// not the ids of every later frame, and a slow first frame (more than a period
// after its trigger) still gets its own id; a stream that started behind (its
// first firings never answered) is matched again within a few frames
// (trigger_reanchors). Firings passed over are counted in trigger_skipped; a
// frame with no firing before it gets -1 (trigger_unmatched). A failed buffer
// answers its firing too. Frames of other trigger modes have triggerId -1.
//
// Loss and reconnection: the camera is lost when Aravis emits control-lost
// (from its heartbeat thread, about 6 s after the camera stops answering: 1 s
// heartbeat period plus 5 s of retries) or when a software trigger is not
// acknowledged (about 2.5 s of GVCP retries). The signal handler only sets a
// flag; the capture thread then releases the stream and the camera (which
// itself takes seconds against a dead device), counts the loss, logs once, and
// retries opening the same device with back-off, re-applying this
// configuration (same region and pixel format, so pool frames still fit).
// Frames resume when it answers; other cameras of the rig are not affected.
//
// Control privilege (GigE Vision): every connection takes the camera's
// control channel. A controller that vanished without releasing it (a process
// killed by the watchdog, a crash) keeps it until the camera misses its
// heartbeat for the camera's heartbeat timeout (bootstrap register 0x0938,
// 3 s by default); connect() waits that out plus kControlWaitMargin, asking
// again every kControlRetry (counters control_wait, control_waits,
// heartbeat_timeout_ms; health names the wait), and then stops any
// acquisition the old controller left running, so that the camera streams to
// this process's port instead of the dead one's.
//
// Stopping (software trigger): the source leaves the group, which stops the
// rig's firing, then waits (at most kStopDrain) for the frames of the firings
// already sent, so that every camera of the rig ends on the same trigger id.
//
// Thread safety: as FrameSource. Threads involved: the control thread
// (open/start/stop), the capture thread (owned), this camera's sender thread
// of the trigger group (fireSoftwareTrigger), Aravis' stream and heartbeat
// threads (internal).
// counters() and connected() from any thread.
class AravisSource final : public FrameSource, public SoftwareTriggerTarget {
 public:
  explicit AravisSource(AravisOptions options);
  ~AravisSource() override;
  AravisSource(const AravisSource&) = delete;
  AravisSource& operator=(const AravisSource&) = delete;

  Status open() override;
  Status start(FrameSink& sink) override;
  void stop() override;

  std::string name() const override;
  cv::Size frameSize() const override { return size_; }
  int frameType() const override { return type_; }
  std::int64_t framePeriodNs() const override;
  // Keys: frames, dropped_no_buffer, dropped_format_mismatch,
  // drop_missing_packets, drop_timeout, drop_size_mismatch, drop_aborted,
  // drop_wrong_packet_id, drop_other_status, frame_id_gaps, frame_id_resets,
  // trigger_unmatched, trigger_skipped, trigger_reanchors, triggers_sent, trigger_failures,
  // connected, connection_lost, reconnects, reconnect_attempts, control_wait (1 while waiting
  // for the control privilege), control_waits, heartbeat_timeout_ms, and the Aravis stream
  // statistics summed over connections: stream_completed_buffers, stream_failures,
  // stream_underruns, stream_timeouts, stream_missing_frames, stream_received_packets,
  // stream_missing_packets, stream_resend_requests, stream_resent_packets.
  SourceCounters counters() const override;

  // Whether the camera answers and streams (false while lost/reconnecting).
  bool connected() const { return connected_.load(std::memory_order_acquire); }

  FireResult fireSoftwareTrigger(std::int64_t triggerId) override;

 private:
  struct Session;  // the Aravis objects of one connection
  enum StatIndex : int {
    kCompleted,
    kFailures,
    kUnderruns,
    kTimeouts,
    kMissingFrames,
    kReceivedPackets,
    kMissingPackets,
    kResendRequests,
    kResentPackets,
    kStatCount
  };
  static constexpr std::size_t kTriggerRing = 256;  // firings in flight per camera

  Status validateOptions() const;
  Result<std::unique_ptr<Session>> connect();  // open + control + configure, no stream
  // GigE: waits (bounded by the camera's heartbeat timeout) for the control
  // privilege another controller holds; a no-op where it is ours.
  Status takeControl(Session& session);
  Status configure(Session& session);
  Status startStreaming(Session& session);  // buffers, stream, acquisition, arm
  void closeSession(std::unique_ptr<Session> session, bool deviceAlive);
  void run(FrameSink* sink);
  void handleBuffer(void* buffer, FrameSink& sink);
  std::uint64_t unwrapFrameId(std::uint64_t frameId);
  // Feeds clockWatch_; on a jump, counts it and drops the trigger matcher's
  // camera-time reference.
  void watchClock(std::int64_t deviceNs, std::int64_t receivedMonotonicNs);
  // The id of the firing the frame answers (-1: none) and, in *firedNs, when
  // that firing was sent (CLOCK_MONOTONIC; untouched when none).
  std::int64_t matchTrigger(std::int64_t leaderMonotonicNs, std::int64_t deviceNs,
                            std::int64_t* firedNs);
  void snapshotStreamStats(Session& session, bool closing);
  void handleLoss();
  void markLost(const char* why);

  static void onControlLost(void* device, void* self);

  AravisOptions options_;
  std::string name_;
  cv::Size size_;
  int type_ = -1;
  int bytesPerPixel_ = 0;
  std::uint32_t arvPixelFormat_ = 0;
  std::int64_t periodNs_ = 0;
  bool resolved_ = false;  // size_/type_ learned by the first open()

  // The current connection. Swapped only by the capture thread (or the control
  // thread before the capture thread runs / after it joined), under
  // sessionMutex_, which the trigger thread holds while it sends a trigger.
  mutable std::mutex sessionMutex_;
  std::unique_ptr<Session> session_;
  std::atomic<bool> armed_{false};  // streaming: triggers may be sent

  std::thread thread_;
  std::atomic<bool> stopRequested_{false};
  std::mutex waitMutex_;
  std::condition_variable waitCv_;
  std::atomic<bool> lost_{false};
  std::atomic<const char*> lostReason_{""};  // a static string: why lost_ was set
  std::atomic<bool> connected_{false};

  // Software trigger ids: written by the trigger thread (slot, then count with
  // release), read by the capture thread (count with acquire, then slot).
  std::array<std::atomic<std::int64_t>, kTriggerRing> triggerRing_{};
  std::array<std::atomic<std::int64_t>, kTriggerRing> triggerSentNs_{};  // CLOCK_MONOTONIC
  std::atomic<std::uint64_t> triggersPublished_{0};
  std::uint64_t triggersConsumed_ = 0;  // capture thread only
  // triggersConsumed_ as seen from stop() (which waits for the last frames).
  std::atomic<std::uint64_t> triggersAnswered_{0};
  bool haveLastFrameId_ = false;  // capture thread only
  std::uint64_t lastFrameId_ = 0;
  std::uint64_t unwrappedFrameId_ = 0;
  TriggerMatcher matcher_;  // capture thread only
  // Frames that answered no firing, logged per stream (then only counted).
  static constexpr int kUnmatchedLogged = 3;
  int unmatchedLogged_ = 0;       // capture thread only
  ClockJumpDetector clockWatch_;  // capture thread only

  std::chrono::steady_clock::time_point lastStatsSnapshot_{};
  std::array<std::uint64_t, kStatCount> statsBase_{};  // closed connections, capture thread
  std::array<std::atomic<std::uint64_t>, kStatCount> stats_{};  // base + current

  std::atomic<std::uint64_t> frames_{0};
  std::atomic<std::uint64_t> droppedNoBuffer_{0};
  std::atomic<std::uint64_t> droppedFormatMismatch_{0};
  std::atomic<std::uint64_t> dropMissingPackets_{0};
  std::atomic<std::uint64_t> dropTimeout_{0};
  std::atomic<std::uint64_t> dropSizeMismatch_{0};
  std::atomic<std::uint64_t> dropAborted_{0};
  std::atomic<std::uint64_t> dropWrongPacketId_{0};
  std::atomic<std::uint64_t> dropOtherStatus_{0};
  std::atomic<std::uint64_t> frameIdGaps_{0};
  std::atomic<std::uint64_t> frameIdResets_{0};
  std::atomic<std::uint64_t> triggerUnmatched_{0};
  std::atomic<std::uint64_t> triggerSkipped_{0};
  std::atomic<std::uint64_t> triggerReanchors_{0};
  std::atomic<std::uint64_t> triggersSent_{0};
  std::atomic<std::uint64_t> triggerFailures_{0};
  std::atomic<std::uint64_t> connectionLost_{0};
  std::atomic<std::uint64_t> reconnects_{0};
  std::atomic<std::uint64_t> reconnectAttempts_{0};
  std::atomic<bool> waitingForControl_{false};
  std::atomic<std::uint64_t> controlWaits_{0};
  std::atomic<std::uint64_t> heartbeatTimeoutMs_{0};  // read when a wait began
  std::atomic<std::uint64_t> clockJumps_{0};
  std::atomic<std::uint64_t> clockJumpsBackward_{0};
  std::atomic<std::uint64_t> lastClockJumpAbsMs_{0};
};

}  // namespace alignd
