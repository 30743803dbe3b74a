#include "drivers/aravis/aravis_source.h"
#include "daemon/core/realtime.h"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <utility>

#include <arv.h>
#include <pthread.h>
#include <spdlog/spdlog.h>

#include "daemon/core/clock.h"

namespace alignd {

namespace {

constexpr guint64 kPopTimeoutUs = 100'000;  // how often the capture thread looks at its flags
constexpr auto kStatsInterval = std::chrono::seconds(1);
constexpr auto kStopDrain = std::chrono::milliseconds(500);  // frames of triggers already sent

// The GigE Vision bootstrap register "Heartbeat Timeout" (ms; Aravis names
// it ARV_GVBS_HEARTBEAT_TIMEOUT_OFFSET in a private header). Reading it needs
// no control privilege and, unlike a read of the control channel privilege
// register, does not count as the controller's heartbeat on the fake camera.
constexpr guint64 kGevHeartbeatTimeoutRegister = 0x0938;
constexpr std::uint32_t kDefaultHeartbeatTimeoutMs = 3000;  // when it cannot be read
// Waiting for the control privilege: how often to ask, and how long past the
// camera's heartbeat timeout (counted from the first refusal) before another
// application is taken to hold it for good.
constexpr auto kControlRetry = std::chrono::milliseconds(200);
constexpr auto kControlWaitMargin = std::chrono::milliseconds(2000);

// The Aravis stream statistics kept, in StatIndex order, by their info names.
constexpr const char* kStatInfoNames[] = {
    "n_completed_buffers", "n_failures",        "n_underruns",
    "n_timeouts",          "n_missing_frames",  "n_received_packets",
    "n_missing_packets",   "n_resend_requests", "n_resent_packets",
};
constexpr const char* kStatCounterNames[] = {
    "stream_completed_buffers", "stream_failures",        "stream_underruns",
    "stream_timeouts",          "stream_missing_frames",  "stream_received_packets",
    "stream_missing_packets",   "stream_resend_requests", "stream_resent_packets",
};

struct PixelFormatInfo {
  const char* name;
  ArvPixelFormat format;
  int cvType;
  int bytesPerPixel;
};

constexpr PixelFormatInfo kPixelFormats[] = {
    {"Mono8", ARV_PIXEL_FORMAT_MONO_8, CV_8UC1, 1},
    {"Mono10", ARV_PIXEL_FORMAT_MONO_10, CV_16UC1, 2},
    {"Mono12", ARV_PIXEL_FORMAT_MONO_12, CV_16UC1, 2},
    {"Mono16", ARV_PIXEL_FORMAT_MONO_16, CV_16UC1, 2},
};

const PixelFormatInfo* findPixelFormat(const std::string& name) {
  for (const auto& info : kPixelFormats) {
    if (name == info.name) return &info;
  }
  return nullptr;
}

// Takes a GError's message and frees it.
std::string takeMessage(GError*& error) {
  std::string message = error != nullptr ? error->message : "unknown error";
  g_clear_error(&error);
  return message;
}

void fixedName(char (&out)[16], int camera) {
  std::snprintf(out, sizeof out, "alignd-arv%d", camera);
}

}  // namespace

// The Aravis objects of one connection to the camera. Deleted by closeSession().
struct AravisSource::Session {
  ArvCamera* camera = nullptr;
  ArvStream* stream = nullptr;
  gulong lostHandler = 0;
  std::array<int, AravisSource::kStatCount> infoIds{};  // -1: this stream has no such info
};

Result<AravisTriggerMode> parseAravisTriggerMode(std::string_view text) {
  if (text == "free_run") return AravisTriggerMode::kFreeRun;
  if (text == "software") return AravisTriggerMode::kSoftware;
  if (text == "hardware") return AravisTriggerMode::kHardware;
  return Status::error("trigger mode '" + std::string(text) +
                       "' is not one of free_run, software, hardware");
}

const char* toString(AravisTriggerMode mode) {
  switch (mode) {
    case AravisTriggerMode::kFreeRun:
      return "free_run";
    case AravisTriggerMode::kSoftware:
      return "software";
    case AravisTriggerMode::kHardware:
      return "hardware";
  }
  return "unknown";
}

AravisSource::AravisSource(AravisOptions options)
    : options_(std::move(options)),
      clockWatch_(std::chrono::nanoseconds(options_.clockJumpThreshold).count()) {
  const std::string& selector = !options_.address.empty()    ? options_.address
                                : !options_.deviceId.empty() ? options_.deviceId
                                                             : options_.serial;
  name_ = "aravis:" + selector;
  for (auto& slot : triggerRing_) slot.store(-1, std::memory_order_relaxed);
  for (auto& slot : triggerSentNs_) slot.store(0, std::memory_order_relaxed);
}

AravisSource::~AravisSource() {
  stop();
  closeSession(std::move(session_), connected());
}

std::string AravisSource::name() const {
  return name_;
}

std::int64_t AravisSource::framePeriodNs() const {
  if (options_.triggerMode == AravisTriggerMode::kSoftware && options_.triggerGroup != nullptr) {
    return options_.triggerGroup->periodNs();
  }
  return periodNs_;
}

Status AravisSource::validateOptions() const {
  const std::string where = "camera " + std::to_string(options_.camera) + " (aravis)";
  if (options_.address.empty() && options_.deviceId.empty() && options_.serial.empty()) {
    return Status::error(where + ": one of address, device_id, serial is required");
  }
  if (findPixelFormat(options_.pixelFormat) == nullptr) {
    return Status::error(where + ": pixel_format '" + options_.pixelFormat +
                         "' is not supported (Mono8, Mono10, Mono12, Mono16)");
  }
  if (options_.x < 0 || options_.y < 0 || options_.width < 0 || options_.height < 0) {
    return Status::error(where + ": region x, y, width, height must be >= 0");
  }
  if (options_.nBuffers < 2) {
    return Status::error(where + ": n_buffers must be at least 2, not " +
                         std::to_string(options_.nBuffers));
  }
  if (options_.triggerMode == AravisTriggerMode::kSoftware && options_.triggerGroup == nullptr) {
    return Status::error(where + ": trigger mode software needs the rig's software trigger");
  }
  if (options_.triggerMode == AravisTriggerMode::kHardware && options_.triggerSource.empty()) {
    return Status::error(where + ": trigger mode hardware needs trigger_source (e.g. Line1)");
  }
  if (options_.reconnectInitial.count() <= 0 || options_.reconnectMax < options_.reconnectInitial) {
    return Status::error(where + ": reconnect back-off must be > 0 and max >= initial");
  }
  return Status::ok();
}

Status AravisSource::open() {
  if (Status status = validateOptions(); !status) return status;
  if (session_ != nullptr) return Status::error(name_ + ": already open");
  auto session = connect();
  if (!session) return session.status();
  std::lock_guard lock(sessionMutex_);
  session_ = std::move(session.value());
  connected_.store(true, std::memory_order_release);
  return Status::ok();
}

Result<std::unique_ptr<AravisSource::Session>> AravisSource::connect() {
  const std::string selector = name_.substr(std::strlen("aravis:"));
  GError* error = nullptr;
  // An address is opened directly (arv_gv_interface_camera_locate); ids and
  // serials go through discovery.
  ArvCamera* camera = arv_camera_new(selector.c_str(), &error);
  if (camera == nullptr) return Status::error(name_ + ": cannot open: " + takeMessage(error));
  auto session = std::make_unique<Session>();
  session->camera = camera;
  session->infoIds.fill(-1);
  if (Status status = takeControl(*session); !status) {
    closeSession(std::move(session), false);
    return status;
  }
  if (Status status = configure(*session); !status) {
    closeSession(std::move(session), true);
    return status;
  }
  // Emitted from Aravis' heartbeat thread; the handler only sets a flag, so no
  // GMainLoop is involved.
  session->lostHandler = g_signal_connect(arv_camera_get_device(camera), "control-lost",
                                          G_CALLBACK(&AravisSource::onControlLost), this);
  return session;
}

Status AravisSource::takeControl(Session& session) {
  ArvDevice* device = arv_camera_get_device(session.camera);
  if (!ARV_IS_GV_DEVICE(device) || arv_gv_device_is_controller(ARV_GV_DEVICE(device))) {
    return Status::ok();
  }
  // arv_camera_new() asked for the privilege and was refused (its writes go
  // unanswered): another application controls the camera. A process that was
  // killed (a watchdog restart, a crash) keeps it until the camera misses its
  // heartbeat for the heartbeat timeout; so wait that out, then some more.
  GError* error = nullptr;
  guint32 timeoutMs = 0;
  if (!arv_device_read_register(device, kGevHeartbeatTimeoutRegister, &timeoutMs, &error) ||
      timeoutMs == 0) {
    g_clear_error(&error);
    timeoutMs = kDefaultHeartbeatTimeoutMs;
  }
  heartbeatTimeoutMs_.store(timeoutMs, std::memory_order_relaxed);
  controlWaits_.fetch_add(1, std::memory_order_relaxed);
  waitingForControl_.store(true, std::memory_order_release);
  spdlog::warn(
      "{}: the camera's control privilege is held by another application (a process that was "
      "killed keeps it until the camera's heartbeat timeout, {} ms); waiting for it",
      name_, timeoutMs);
  const auto t0 = std::chrono::steady_clock::now();
  const auto limit = std::chrono::milliseconds(timeoutMs) + kControlWaitMargin;
  bool taken = false;
  while (!stopRequested_.load(std::memory_order_acquire)) {
    {
      std::unique_lock lock(waitMutex_);
      waitCv_.wait_for(lock, kControlRetry,
                       [this] { return stopRequested_.load(std::memory_order_acquire); });
    }
    taken = arv_gv_device_take_control(ARV_GV_DEVICE(device), nullptr) != FALSE;
    if (taken || std::chrono::steady_clock::now() - t0 > limit) break;
  }
  waitingForControl_.store(false, std::memory_order_release);
  const auto waitedMs =
      std::chrono::duration_cast<std::chrono::milliseconds>(std::chrono::steady_clock::now() - t0)
          .count();
  if (!taken) {
    return Status::error(name_ + ": another application holds the camera's control privilege (" +
                         std::to_string(waitedMs) + " ms waited, heartbeat timeout " +
                         std::to_string(timeoutMs) + " ms)");
  }
  spdlog::info("{}: control privilege taken after waiting {} ms", name_, waitedMs);
  return Status::ok();
}

Status AravisSource::configure(Session& session) {
  ArvCamera* camera = session.camera;
  GError* error = nullptr;
  auto fail = [&](const std::string& what) {
    return Status::error(name_ + ": " + what + ": " + takeMessage(error));
  };

  // An acquisition a previous controller left running (a killed process) is
  // stopped first: a camera may go on streaming to that controller's port
  // (the fake camera does, until acquisition stops), and many lock their
  // image format while acquiring. A camera that is not acquiring ignores it.
  arv_camera_stop_acquisition(camera, &error);
  g_clear_error(&error);

  if (!options_.serial.empty() && (!options_.address.empty() || !options_.deviceId.empty())) {
    const char* serial = arv_camera_get_device_serial_number(camera, &error);
    if (error != nullptr) return fail("reading DeviceSerialNumber");
    if (serial == nullptr || options_.serial != serial) {
      return Status::error(name_ + ": serial is '" + (serial != nullptr ? serial : "") +
                           "', the configuration expects '" + options_.serial + "'");
    }
  }

  const PixelFormatInfo* pixel = findPixelFormat(options_.pixelFormat);
  arv_camera_set_pixel_format(camera, pixel->format, &error);
  if (error != nullptr) return fail("setting PixelFormat to " + options_.pixelFormat);

  int width = options_.width;
  int height = options_.height;
  if (resolved_) {
    width = size_.width;
    height = size_.height;
  } else if (width == 0 || height == 0) {
    // Offsets to 0 first: the bounds of Width depend on OffsetX.
    arv_camera_set_region(camera, 0, 0, 1, 1, &error);
    g_clear_error(&error);  // some cameras refuse 1x1; the bounds are what matter
    int minimum = 0;
    int maximum = 0;
    if (width == 0) {
      arv_camera_get_width_bounds(camera, &minimum, &maximum, &error);
      if (error != nullptr) return fail("reading the Width bounds");
      width = maximum - options_.x;
    }
    if (height == 0) {
      arv_camera_get_height_bounds(camera, &minimum, &maximum, &error);
      if (error != nullptr) return fail("reading the Height bounds");
      height = maximum - options_.y;
    }
  }
  arv_camera_set_region(camera, options_.x, options_.y, width, height, &error);
  if (error != nullptr) return fail("setting the region");
  int gotX = 0;
  int gotY = 0;
  int gotWidth = 0;
  int gotHeight = 0;
  arv_camera_get_region(camera, &gotX, &gotY, &gotWidth, &gotHeight, &error);
  if (error != nullptr) return fail("reading the region back");
  if (gotX != options_.x || gotY != options_.y || gotWidth != width || gotHeight != height) {
    return Status::error(name_ + ": region " + std::to_string(width) + "x" +
                         std::to_string(height) + "+" + std::to_string(options_.x) + "+" +
                         std::to_string(options_.y) + " not accepted, the camera has " +
                         std::to_string(gotWidth) + "x" + std::to_string(gotHeight) + "+" +
                         std::to_string(gotX) + "+" + std::to_string(gotY));
  }

  if (options_.exposureUs > 0.0) {
    if (arv_camera_is_exposure_auto_available(camera, nullptr)) {
      arv_camera_set_exposure_time_auto(camera, ARV_AUTO_OFF, &error);
      if (error != nullptr) return fail("setting ExposureAuto to Off");
    }
    arv_camera_set_exposure_time(camera, options_.exposureUs, &error);
    if (error != nullptr) return fail("setting exposure_us " + std::to_string(options_.exposureUs));
  }
  if (options_.gain >= 0.0) {
    if (arv_camera_is_gain_auto_available(camera, nullptr)) {
      arv_camera_set_gain_auto(camera, ARV_AUTO_OFF, &error);
      if (error != nullptr) return fail("setting GainAuto to Off");
    }
    arv_camera_set_gain(camera, options_.gain, &error);
    if (error != nullptr) return fail("setting gain " + std::to_string(options_.gain));
  }

  arv_camera_set_acquisition_mode(camera, ARV_ACQUISITION_MODE_CONTINUOUS, &error);
  if (error != nullptr) return fail("setting AcquisitionMode to Continuous");

  // The frame rate before the trigger: Aravis' set_frame_rate switches the
  // FrameStart trigger off on some vendors' cameras.
  if (options_.frameRate > 0.0 && options_.triggerMode != AravisTriggerMode::kSoftware) {
    arv_camera_set_frame_rate(camera, options_.frameRate, &error);
    if (error != nullptr) return fail("setting frame_rate " + std::to_string(options_.frameRate));
  }
  switch (options_.triggerMode) {
    case AravisTriggerMode::kFreeRun:
      arv_camera_clear_triggers(camera, &error);
      if (error != nullptr) return fail("switching the triggers off");
      break;
    case AravisTriggerMode::kSoftware:
      // FrameStart, TriggerMode On, TriggerSource Software, others off.
      arv_camera_set_trigger(camera, "Software", &error);
      if (error != nullptr) return fail("setting the software trigger");
      break;
    case AravisTriggerMode::kHardware:
      arv_camera_set_trigger(camera, options_.triggerSource.c_str(), &error);
      if (error != nullptr) return fail("setting trigger_source " + options_.triggerSource);
      if (!options_.triggerActivation.empty()) {
        arv_camera_set_string(camera, "TriggerActivation", options_.triggerActivation.c_str(),
                              &error);
        if (error != nullptr) {
          return fail("setting trigger_activation " + options_.triggerActivation);
        }
      }
      break;
  }

  if (!resolved_) {
    size_ = cv::Size(width, height);
    type_ = pixel->cvType;
    bytesPerPixel_ = pixel->bytesPerPixel;
    arvPixelFormat_ = pixel->format;
    if (options_.triggerMode != AravisTriggerMode::kSoftware &&
        arv_camera_is_frame_rate_available(camera, nullptr)) {
      const double fps = arv_camera_get_frame_rate(camera, nullptr);
      periodNs_ = fps > 0.0 ? static_cast<std::int64_t>(std::llround(1e9 / fps)) : 0;
    }
    resolved_ = true;
  }
  return Status::ok();
}

Status AravisSource::startStreaming(Session& session) {
  GError* error = nullptr;
  const guint payload = arv_camera_get_payload(session.camera, &error);
  if (error != nullptr)
    return Status::error(name_ + ": reading PayloadSize: " + takeMessage(error));
  session.stream = arv_camera_create_stream(session.camera, nullptr, nullptr, &error);
  if (session.stream == nullptr) {
    return Status::error(name_ + ": cannot create the stream: " + takeMessage(error));
  }
  const guint nInfos = arv_stream_get_n_infos(session.stream);
  for (int i = 0; i < kStatCount; ++i) {
    for (guint id = 0; id < nInfos; ++id) {
      const char* infoName = arv_stream_get_info_name(session.stream, id);
      if (infoName != nullptr && std::strcmp(infoName, kStatInfoNames[i]) == 0) {
        session.infoIds[static_cast<std::size_t>(i)] = static_cast<int>(id);
      }
    }
  }
  if (ARV_IS_GV_STREAM(session.stream)) {
    g_object_set(session.stream, "packet-resend",
                 options_.packetResend ? ARV_GV_STREAM_PACKET_RESEND_ALWAYS
                                       : ARV_GV_STREAM_PACKET_RESEND_NEVER,
                 nullptr);
  }
  for (int i = 0; i < options_.nBuffers; ++i) {
    arv_stream_push_buffer(session.stream, arv_buffer_new_allocate(payload));
  }
  // A new stream: frames answer only the firings sent from now on.
  triggersConsumed_ = triggersPublished_.load(std::memory_order_acquire);
  triggersAnswered_.store(triggersConsumed_, std::memory_order_release);
  haveLastFrameId_ = false;
  unmatchedLogged_ = 0;
  matcher_.reset();
  clockWatch_.restart();
  arv_camera_start_acquisition(session.camera, &error);
  if (error != nullptr) return Status::error(name_ + ": AcquisitionStart: " + takeMessage(error));
  armed_.store(true, std::memory_order_release);
  return Status::ok();
}

void AravisSource::closeSession(std::unique_ptr<Session> session, bool deviceAlive) {
  if (session == nullptr) return;
  if (session->stream != nullptr) snapshotStreamStats(*session, true);
  if (deviceAlive && session->stream != nullptr) {
    GError* error = nullptr;
    arv_camera_stop_acquisition(session->camera, &error);
    g_clear_error(&error);  // nothing more to do with a camera that refuses to stop
  }
  // The stream first: its finalisation joins Aravis' receive thread and frees
  // the buffers; then the camera, which stops the heartbeat thread.
  if (session->stream != nullptr) g_object_unref(session->stream);
  if (session->camera != nullptr) {
    if (session->lostHandler != 0) {
      g_signal_handler_disconnect(arv_camera_get_device(session->camera), session->lostHandler);
    }
    g_object_unref(session->camera);
  }
}

Status AravisSource::start(FrameSink& sink) {
  if (session_ == nullptr) return Status::error(name_ + ": start() before open()");
  if (thread_.joinable()) return Status::error(name_ + ": already started");
  if (Status status = startStreaming(*session_); !status) return status;
  stopRequested_.store(false, std::memory_order_release);
  lastStatsSnapshot_ = std::chrono::steady_clock::now();
  thread_ = std::thread([this, &sink] {
    applyRealtime(ThreadRole::kCapture);  // the config's realtime.capture, if any
    run(&sink);
  });
  char threadName[16];
  fixedName(threadName, options_.camera);
  pthread_setname_np(thread_.native_handle(), threadName);
  if (options_.triggerMode == AravisTriggerMode::kSoftware) options_.triggerGroup->join(this);
  return Status::ok();
}

void AravisSource::stop() {
  if (options_.triggerMode == AravisTriggerMode::kSoftware && options_.triggerGroup != nullptr) {
    options_.triggerGroup->leave(this);  // no firing of ours in progress after this
    // The frames of the firings already sent are on their way: take them, so
    // that the rig's cameras end on the same trigger id.
    const std::uint64_t sent = triggersPublished_.load(std::memory_order_acquire);
    const auto deadline = std::chrono::steady_clock::now() + kStopDrain;
    std::unique_lock lock(waitMutex_);
    while (thread_.joinable() && connected() &&
           triggersAnswered_.load(std::memory_order_acquire) < sent &&
           std::chrono::steady_clock::now() < deadline) {
      waitCv_.wait_for(lock, std::chrono::milliseconds(10));
    }
  }
  if (!thread_.joinable()) return;
  {
    std::lock_guard lock(waitMutex_);
    stopRequested_.store(true, std::memory_order_release);
  }
  waitCv_.notify_all();
  thread_.join();
}

AravisSource::FireResult AravisSource::fireSoftwareTrigger(std::int64_t triggerId) {
  std::lock_guard lock(sessionMutex_);
  if (!armed_.load(std::memory_order_acquire) || session_ == nullptr) return FireResult::kSkipped;
  // Published before the command, so that the frame it starts always finds it.
  const std::uint64_t n = triggersPublished_.load(std::memory_order_relaxed);
  triggerRing_[n % kTriggerRing].store(triggerId, std::memory_order_relaxed);
  triggerSentNs_[n % kTriggerRing].store(monotonicNs(), std::memory_order_relaxed);
  triggersPublished_.store(n + 1, std::memory_order_release);
  GError* error = nullptr;
  arv_camera_software_trigger(session_->camera, &error);
  if (error != nullptr) {
    g_clear_error(&error);
    triggerFailures_.fetch_add(1, std::memory_order_relaxed);
    armed_.store(false, std::memory_order_release);
    markLost("software trigger not acknowledged");
    return FireResult::kFailed;
  }
  triggersSent_.fetch_add(1, std::memory_order_relaxed);
  return FireResult::kSent;
}

void AravisSource::onControlLost(void* /*device*/, void* self) {
  static_cast<AravisSource*>(self)->markLost("control-lost: heartbeat not answered");
}

void AravisSource::markLost(const char* why) {
  if (lost_.load(std::memory_order_acquire)) return;
  lostReason_.store(why, std::memory_order_relaxed);
  lost_.store(true, std::memory_order_release);
}

void AravisSource::run(FrameSink* sink) {
  while (!stopRequested_.load(std::memory_order_acquire)) {
    if (lost_.load(std::memory_order_acquire) || session_ == nullptr) {
      handleLoss();
      continue;
    }
    Session& session = *session_;  // only this thread replaces it while running
    ArvBuffer* buffer = arv_stream_timeout_pop_buffer(session.stream, kPopTimeoutUs);
    if (buffer != nullptr) {
      handleBuffer(buffer, *sink);
      arv_stream_push_buffer(session.stream, buffer);
    }
    const auto now = std::chrono::steady_clock::now();
    if (now - lastStatsSnapshot_ >= kStatsInterval) {
      lastStatsSnapshot_ = now;
      snapshotStreamStats(session, false);
    }
  }
  armed_.store(false, std::memory_order_release);
  std::unique_ptr<Session> session;
  {
    std::lock_guard lock(sessionMutex_);
    session = std::move(session_);
  }
  closeSession(std::move(session), !lost_.load(std::memory_order_acquire));
  connected_.store(false, std::memory_order_release);
}

void AravisSource::handleLoss() {
  armed_.store(false, std::memory_order_release);
  std::unique_ptr<Session> old;
  {
    std::lock_guard lock(sessionMutex_);  // waits for a trigger being sent to finish
    old = std::move(session_);
  }
  if (old != nullptr) {
    connected_.store(false, std::memory_order_release);
    connectionLost_.fetch_add(1, std::memory_order_relaxed);
    spdlog::warn("{}: camera lost ({}); releasing it and reconnecting", name_,
                 lostReason_.load(std::memory_order_relaxed));
    const auto t0 = std::chrono::steady_clock::now();
    closeSession(std::move(old), false);
    spdlog::debug(
        "{}: released the lost camera in {} ms", name_,
        std::chrono::duration_cast<std::chrono::milliseconds>(std::chrono::steady_clock::now() - t0)
            .count());
  }
  // The old device's heartbeat thread is gone: a later loss is a new one.
  lost_.store(false, std::memory_order_release);

  auto backoff = options_.reconnectInitial;
  std::uint64_t attempts = 0;
  while (!stopRequested_.load(std::memory_order_acquire)) {
    ++attempts;
    reconnectAttempts_.fetch_add(1, std::memory_order_relaxed);
    auto session = connect();
    Status status = session.status();
    if (session) {
      {
        std::lock_guard lock(sessionMutex_);
        session_ = std::move(session.value());
      }
      status = startStreaming(*session_);
      if (status) {
        connected_.store(true, std::memory_order_release);
        reconnects_.fetch_add(1, std::memory_order_relaxed);
        spdlog::info("{}: reconnected after {} attempt(s)", name_, attempts);
        return;
      }
      armed_.store(false, std::memory_order_release);
      std::unique_ptr<Session> failed;
      {
        std::lock_guard lock(sessionMutex_);
        failed = std::move(session_);
      }
      closeSession(std::move(failed), true);
      lost_.store(false, std::memory_order_release);
    }
    if (attempts == 1) {
      spdlog::info("{}: not back yet ({}); retrying with back-off up to {} ms", name_,
                   status.message(), options_.reconnectMax.count());
    } else {
      spdlog::debug("{}: reconnect attempt {} failed: {}", name_, attempts, status.message());
    }
    std::unique_lock lock(waitMutex_);
    waitCv_.wait_for(lock, backoff,
                     [this] { return stopRequested_.load(std::memory_order_acquire); });
    backoff = std::min(backoff * 2, options_.reconnectMax);
  }
}

std::uint64_t AravisSource::unwrapFrameId(std::uint64_t frameId) {
  constexpr std::uint64_t kMax16 = 0xFFFF;
  std::uint64_t delta = 1;
  if (!haveLastFrameId_) {
    unwrappedFrameId_ = frameId;
    haveLastFrameId_ = true;
    delta = 0;  // the first frame of a stream
  } else if (frameId > lastFrameId_) {
    delta = frameId - lastFrameId_;
  } else if (lastFrameId_ <= kMax16 && frameId <= kMax16 && lastFrameId_ - frameId > kMax16 / 2) {
    // 16-bit GVSP block id wrap: 0 is reserved, 65535 is followed by 1.
    delta = frameId == 0 ? kMax16 + 1 - lastFrameId_ : frameId + kMax16 - lastFrameId_;
  } else {
    // The camera restarted its count (or repeated an id): start again from here.
    frameIdResets_.fetch_add(1, std::memory_order_relaxed);
    delta = 1;
  }
  unwrappedFrameId_ += delta;
  lastFrameId_ = frameId;
  if (delta > 1) frameIdGaps_.fetch_add(delta - 1, std::memory_order_relaxed);
  return unwrappedFrameId_;
}

void AravisSource::watchClock(std::int64_t deviceNs, std::int64_t receivedMonotonicNs) {
  const std::int64_t jump = clockWatch_.observe(deviceNs, receivedMonotonicNs);
  if (jump == 0) return;
  // Camera time since the last answered firing no longer measures host time.
  matcher_.reset();
  clockJumps_.store(clockWatch_.jumps(), std::memory_order_relaxed);
  clockJumpsBackward_.store(clockWatch_.backward(), std::memory_order_relaxed);
  lastClockJumpAbsMs_.store(static_cast<std::uint64_t>(std::llabs(jump) / 1'000'000),
                            std::memory_order_relaxed);
  spdlog::warn(
      "{}: the camera's clock jumped {:+.3f} s against the host's (jump {}); pairing uses "
      "host time and goes on",
      name_, static_cast<double>(jump) * 1e-9, clockWatch_.jumps());
}

std::int64_t AravisSource::matchTrigger(std::int64_t leaderMonotonicNs, std::int64_t deviceNs,
                                        std::int64_t* firedNs) {
  if (options_.triggerMode != AravisTriggerMode::kSoftware) return -1;
  const std::uint64_t published = triggersPublished_.load(std::memory_order_acquire);
  if (published > triggersConsumed_ + kTriggerRing) {
    triggerSkipped_.fetch_add(published - kTriggerRing - triggersConsumed_,
                              std::memory_order_relaxed);
    triggersConsumed_ = published - kTriggerRing;
    matcher_.reset();
  }
  auto sentNs = [this](std::uint64_t n) {
    return triggerSentNs_[n % kTriggerRing].load(std::memory_order_relaxed);
  };
  // Causality: only firings sent before the leader arrived can be answered.
  std::uint64_t end = triggersConsumed_;
  while (end < published && sentNs(end) <= leaderMonotonicNs) ++end;
  if (end == triggersConsumed_) {
    // More frames than firings: the camera ran a firing twice, or sent a
    // frame of its own. It goes on without an id (pairing falls back to time;
    // a frame with a bad status is still dropped below).
    const std::uint64_t unmatched = triggerUnmatched_.fetch_add(1, std::memory_order_relaxed) + 1;
    if (unmatchedLogged_ < kUnmatchedLogged) {
      ++unmatchedLogged_;
      if (published > triggersConsumed_) {
        spdlog::warn(
            "{}: a frame received {:.1f} ms before the next firing was sent answers none; "
            "it has no trigger id ({} so far)",
            name_, static_cast<double>(sentNs(triggersConsumed_) - leaderMonotonicNs) * 1e-6,
            unmatched);
      } else {
        spdlog::warn(
            "{}: a frame answers no firing (all {} sent were answered); it has no trigger "
            "id ({} so far)",
            name_, published, unmatched);
      }
    }
    return -1;
  }
  std::array<std::int64_t, kTriggerRing> offered;
  for (std::uint64_t n = triggersConsumed_; n < end; ++n)
    offered[n - triggersConsumed_] = sentNs(n);
  const TriggerMatcher::Choice choice =
      matcher_.choose(offered.data(), static_cast<std::size_t>(end - triggersConsumed_),
                      leaderMonotonicNs, deviceNs);
  const std::uint64_t match = triggersConsumed_ + choice.index;
  if (choice.reanchored) {
    triggerReanchors_.store(matcher_.reanchors(), std::memory_order_relaxed);
    spdlog::warn(
        "{}: frames kept answering older firings than the camera's clock says; matched "
        "again from firing {} (re-anchor {})",
        name_, triggerRing_[match % kTriggerRing].load(std::memory_order_relaxed),
        matcher_.reanchors());
  }
  if (match > triggersConsumed_) {
    triggerSkipped_.fetch_add(match - triggersConsumed_, std::memory_order_relaxed);
  }
  const std::int64_t id = triggerRing_[match % kTriggerRing].load(std::memory_order_relaxed);
  *firedNs = sentNs(match);
  triggersConsumed_ = match + 1;
  triggersAnswered_.store(triggersConsumed_, std::memory_order_release);
  return id;
}

void AravisSource::handleBuffer(void* opaque, FrameSink& sink) {
  ArvBuffer* buffer = static_cast<ArvBuffer*>(opaque);
  const std::int64_t hostMonotonic = monotonicNs();
  const std::int64_t hostRealtime = realtimeNs();
  const ArvBufferStatus status = arv_buffer_get_status(buffer);
  const std::uint64_t sequence = unwrapFrameId(arv_buffer_get_frame_id(buffer));
  // When Aravis received the leader packet (ns, CLOCK_REALTIME), else now; and
  // the same instant on CLOCK_MONOTONIC, so that a step of the host's own wall
  // clock is taken neither for one of the camera's nor into the capture time.
  const auto received = static_cast<std::int64_t>(arv_buffer_get_system_timestamp(buffer));
  const std::int64_t receivedNs = received > 0 ? received : hostRealtime;
  const std::int64_t receivedMonoNs = receivedNs - (hostRealtime - hostMonotonic);
  const auto deviceNs = static_cast<std::int64_t>(arv_buffer_get_timestamp(buffer));
  if (status == ARV_BUFFER_STATUS_SUCCESS) watchClock(deviceNs, receivedMonoNs);
  std::int64_t captureNs = receivedMonoNs;  // the firing's time, when it answers one
  const std::int64_t triggerId = matchTrigger(receivedMonoNs, deviceNs, &captureNs);

  switch (status) {
    case ARV_BUFFER_STATUS_SUCCESS:
      break;
    case ARV_BUFFER_STATUS_MISSING_PACKETS:
      dropMissingPackets_.fetch_add(1, std::memory_order_relaxed);
      return;
    case ARV_BUFFER_STATUS_TIMEOUT:
      dropTimeout_.fetch_add(1, std::memory_order_relaxed);
      return;
    case ARV_BUFFER_STATUS_SIZE_MISMATCH:
      dropSizeMismatch_.fetch_add(1, std::memory_order_relaxed);
      return;
    case ARV_BUFFER_STATUS_ABORTED:
      dropAborted_.fetch_add(1, std::memory_order_relaxed);
      return;
    case ARV_BUFFER_STATUS_WRONG_PACKET_ID:
      dropWrongPacketId_.fetch_add(1, std::memory_order_relaxed);
      return;
    default:
      dropOtherStatus_.fetch_add(1, std::memory_order_relaxed);
      return;
  }

  std::size_t dataSize = 0;
  const void* data = arv_buffer_get_image_data(buffer, &dataSize);
  const std::size_t rowBytes = static_cast<std::size_t>(size_.width) * bytesPerPixel_;
  gint paddingX = 0;
  gint paddingY = 0;
  arv_buffer_get_image_padding(buffer, &paddingX, &paddingY);
  const std::size_t srcStride = rowBytes + static_cast<std::size_t>(std::max(paddingX, 0));
  if (data == nullptr || arv_buffer_get_image_width(buffer) != size_.width ||
      arv_buffer_get_image_height(buffer) != size_.height ||
      arv_buffer_get_image_pixel_format(buffer) != arvPixelFormat_ ||
      dataSize < srcStride * static_cast<std::size_t>(size_.height - 1) + rowBytes) {
    droppedFormatMismatch_.fetch_add(1, std::memory_order_relaxed);
    return;
  }

  Frame* frame = sink.acquire();
  if (frame == nullptr) {
    droppedNoBuffer_.fetch_add(1, std::memory_order_relaxed);
    return;
  }
  cv::Mat& image = frame->image;
  if (image.cols != size_.width || image.rows != size_.height || image.type() != type_) {
    sink.discard(frame);
    droppedFormatMismatch_.fetch_add(1, std::memory_order_relaxed);
    return;
  }
  const auto* src = static_cast<const std::uint8_t*>(data);
  if (srcStride == rowBytes && image.isContinuous()) {
    std::memcpy(image.data, src, rowBytes * static_cast<std::size_t>(size_.height));
  } else {
    for (int row = 0; row < size_.height; ++row) {
      std::memcpy(image.ptr(row), src + srcStride * static_cast<std::size_t>(row), rowBytes);
    }
  }

  FrameInfo& info = frame->info;
  info.camera = options_.camera;
  info.sequence = sequence;
  info.deviceTimestampNs = deviceNs;
  info.hostMonotonicNs = hostMonotonic;
  info.hostRealtimeNs = hostRealtime;
  info.captureNs = captureNs;
  info.timestampNs = receivedNs;
  info.triggerId = triggerId;
  info.status = FrameStatus::kOk;
  sink.deliver(frame);
  frames_.fetch_add(1, std::memory_order_relaxed);
}

void AravisSource::snapshotStreamStats(Session& session, bool closing) {
  for (std::size_t i = 0; i < kStatCount; ++i) {
    const int id = session.infoIds[i];
    const std::uint64_t value =
        id >= 0 ? arv_stream_get_info_uint64(session.stream, static_cast<guint>(id)) : 0;
    stats_[i].store(statsBase_[i] + value, std::memory_order_relaxed);
    if (closing) statsBase_[i] += value;
  }
}

SourceCounters AravisSource::counters() const {
  auto get = [](const std::atomic<std::uint64_t>& value) {
    return value.load(std::memory_order_relaxed);
  };
  SourceCounters out{
      {"frames", get(frames_)},
      {"dropped_no_buffer", get(droppedNoBuffer_)},
      {"dropped_format_mismatch", get(droppedFormatMismatch_)},
      {"drop_missing_packets", get(dropMissingPackets_)},
      {"drop_timeout", get(dropTimeout_)},
      {"drop_size_mismatch", get(dropSizeMismatch_)},
      {"drop_aborted", get(dropAborted_)},
      {"drop_wrong_packet_id", get(dropWrongPacketId_)},
      {"drop_other_status", get(dropOtherStatus_)},
      {"frame_id_gaps", get(frameIdGaps_)},
      {"frame_id_resets", get(frameIdResets_)},
      {"trigger_unmatched", get(triggerUnmatched_)},
      {"trigger_skipped", get(triggerSkipped_)},
      {"trigger_reanchors", get(triggerReanchors_)},
      {"triggers_sent", get(triggersSent_)},
      {"trigger_failures", get(triggerFailures_)},
      {"connected", connected() ? 1u : 0u},
      {"connection_lost", get(connectionLost_)},
      {"reconnects", get(reconnects_)},
      {"reconnect_attempts", get(reconnectAttempts_)},
      {"control_wait", waitingForControl_.load(std::memory_order_acquire) ? 1u : 0u},
      {"control_waits", get(controlWaits_)},
      {"heartbeat_timeout_ms", heartbeatTimeoutMs_.load(std::memory_order_relaxed)},
      {"clock_jumps", get(clockJumps_)},
      {"clock_jumps_backward", get(clockJumpsBackward_)},
      {"last_clock_jump_abs_ms", get(lastClockJumpAbsMs_)},
  };
  for (std::size_t i = 0; i < kStatCount; ++i) out[kStatCounterNames[i]] = get(stats_[i]);
  return out;
}

}  // namespace alignd
