#include "drivers/v4l2/v4l2_source.h"
#include "daemon/core/realtime.h"

#include <fcntl.h>
#include <linux/videodev2.h>
#include <poll.h>
#include <sys/eventfd.h>
#include <sys/ioctl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cmath>
#include <cstring>

#include "daemon/core/clock.h"
#include "drivers/gpio/trigger_log.h"

namespace alignd {

namespace {

constexpr std::int64_t kNsPerSecond = 1'000'000'000;

// ioctl, retried when a signal interrupts it.
int xioctl(int fd, unsigned long request, void* arg) {
  int rc = 0;
  do {
    rc = ::ioctl(fd, request, arg);
  } while (rc < 0 && errno == EINTR);
  return rc;
}

std::string errnoText(int err) {
  return std::strerror(err);
}

std::string fourccText(std::uint32_t f) {
  std::string s;
  for (int i = 0; i < 4; ++i) s += static_cast<char>((f >> (8 * i)) & 0xff);
  while (!s.empty() && s.back() == ' ') s.pop_back();
  return s;
}

std::string cString(const __u8* text, std::size_t size) {
  const auto* p = reinterpret_cast<const char*>(text);
  return std::string(p, strnlen(p, size));
}

// Frames per second of progressive BT.656/1120 timings, 0 when not computable.
double dvFps(const v4l2_bt_timings& bt) {
  const double total = static_cast<double>(V4L2_DV_BT_FRAME_WIDTH(&bt)) *
                       static_cast<double>(V4L2_DV_BT_FRAME_HEIGHT(&bt));
  return total > 0 ? static_cast<double>(bt.pixelclock) / total : 0.0;
}

// CLOCK_REALTIME - CLOCK_MONOTONIC, from the tightest of a few bracketed reads.
std::int64_t measureRealtimeOffset() {
  std::int64_t best = 0;
  std::int64_t bestSpan = -1;
  for (int i = 0; i < 8; ++i) {
    const std::int64_t m0 = monotonicNs();
    const std::int64_t r = realtimeNs();
    const std::int64_t m1 = monotonicNs();
    if (bestSpan < 0 || m1 - m0 < bestSpan) {
      bestSpan = m1 - m0;
      best = r - (m0 + (m1 - m0) / 2);
    }
  }
  return best;
}

}  // namespace

V4l2Source::V4l2Source(V4l2Options options) : options_(std::move(options)) {}

V4l2Source::~V4l2Source() {
  stop();
  if (stopFd_ >= 0) ::close(stopFd_);
  if (fd_ >= 0) ::close(fd_);
}

Status V4l2Source::open() {
  if (fd_ >= 0) return Status::error(name() + ": already open");
  if (options_.device.empty()) return Status::error("v4l2: device: empty path");
  if (options_.bufferCount < 2 || options_.bufferCount > 32) {
    return Status::error(name() + ": buffer_count: must be in [2, 32], is " +
                         std::to_string(options_.bufferCount));
  }
  if (options_.pollTimeoutMs <= 0) {
    return Status::error(name() + ": poll_timeout_ms: must be > 0, is " +
                         std::to_string(options_.pollTimeoutMs));
  }
  if ((options_.width > 0) != (options_.height > 0) || options_.width < 0 || options_.height < 0) {
    return Status::error(name() + ": width/height: give both (> 0) or neither");
  }

  const int fd = ::open(options_.device.c_str(), O_RDWR | O_NONBLOCK | O_CLOEXEC);
  if (fd < 0) return Status::error(name() + ": cannot open: " + errnoText(errno));
  struct stat st {};
  if (fstat(fd, &st) != 0 || !S_ISCHR(st.st_mode)) {
    ::close(fd);
    return Status::error(name() + ": not a character device");
  }
  fd_ = fd;
  auto fail = [this](std::string message) {
    ::close(fd_);
    fd_ = -1;
    return Status::error(name() + ": " + message);
  };

  v4l2_capability cap{};
  if (xioctl(fd_, VIDIOC_QUERYCAP, &cap) != 0) {
    return fail("not a V4L2 device (VIDIOC_QUERYCAP: " + errnoText(errno) + ")");
  }
  driver_ = cString(cap.driver, sizeof cap.driver);
  card_ = cString(cap.card, sizeof cap.card);
  const std::uint32_t caps =
      (cap.capabilities & V4L2_CAP_DEVICE_CAPS) != 0 ? cap.device_caps : cap.capabilities;
  if ((caps & V4L2_CAP_VIDEO_CAPTURE) == 0) {
    if ((caps & V4L2_CAP_VIDEO_CAPTURE_MPLANE) != 0) {
      return fail("only multi-planar capture is offered, which this source does not support");
    }
    return fail("not a video capture device (driver " + driver_ + ")");
  }
  if ((caps & V4L2_CAP_STREAMING) == 0) return fail("the device offers no streaming I/O");

  if (options_.input >= 0) {
    int input = options_.input;
    if (xioctl(fd_, VIDIOC_S_INPUT, &input) != 0) {
      return fail("input " + std::to_string(options_.input) +
                  ": VIDIOC_S_INPUT failed: " + errnoText(errno));
    }
  }
  if (options_.dvTimingsIndex >= 0 || options_.dvWidth > 0) {
    Status s = selectDvTimings();
    if (!s) return fail(s.message());
  }

  v4l2_format fmt{};
  fmt.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
  if (xioctl(fd_, VIDIOC_G_FMT, &fmt) != 0) return fail("VIDIOC_G_FMT: " + errnoText(errno));
  const std::uint32_t wantWidth =
      options_.width > 0 ? static_cast<std::uint32_t>(options_.width) : fmt.fmt.pix.width;
  const std::uint32_t wantHeight =
      options_.height > 0 ? static_cast<std::uint32_t>(options_.height) : fmt.fmt.pix.height;
  const std::uint32_t wantFourcc = fourccOf(options_.pixelFormat);
  fmt = v4l2_format{};
  fmt.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
  fmt.fmt.pix.width = wantWidth;
  fmt.fmt.pix.height = wantHeight;
  fmt.fmt.pix.pixelformat = wantFourcc;
  fmt.fmt.pix.field = V4L2_FIELD_NONE;
  if (xioctl(fd_, VIDIOC_S_FMT, &fmt) != 0) {
    return fail("pixel_format " + std::string(toString(options_.pixelFormat)) + " " +
                std::to_string(wantWidth) + "x" + std::to_string(wantHeight) +
                ": VIDIOC_S_FMT failed: " + errnoText(errno));
  }
  if (fmt.fmt.pix.pixelformat != wantFourcc) {
    return fail("pixel_format: asked " + std::string(toString(options_.pixelFormat)) +
                ", the device offers " + fourccText(fmt.fmt.pix.pixelformat) + " instead");
  }
  if (fmt.fmt.pix.width != wantWidth || fmt.fmt.pix.height != wantHeight) {
    return fail("size: asked " + std::to_string(wantWidth) + "x" + std::to_string(wantHeight) +
                ", the device offers " + std::to_string(fmt.fmt.pix.width) + "x" +
                std::to_string(fmt.fmt.pix.height) + " instead");
  }
  if (wantWidth == 0 || wantHeight == 0) return fail("the device reports an empty image size");
  size_ = cv::Size(static_cast<int>(wantWidth), static_cast<int>(wantHeight));
  bytesPerLine_ =
      fmt.fmt.pix.bytesperline != 0
          ? fmt.fmt.pix.bytesperline
          : static_cast<std::uint32_t>(packedRowBytes(options_.pixelFormat, size_.width));

  // The frame period: DV timings already set it; otherwise ask the stream.
  if (periodNs_ == 0) {
    v4l2_streamparm parm{};
    parm.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    if (xioctl(fd_, VIDIOC_G_PARM, &parm) == 0 &&
        (parm.parm.capture.capability & V4L2_CAP_TIMEPERFRAME) != 0 &&
        parm.parm.capture.timeperframe.denominator != 0) {
      periodNs_ = static_cast<std::int64_t>(parm.parm.capture.timeperframe.numerator) *
                  kNsPerSecond / parm.parm.capture.timeperframe.denominator;
    }
  }

  stopFd_ = eventfd(0, EFD_CLOEXEC | EFD_NONBLOCK);
  if (stopFd_ < 0) return fail("eventfd: " + errnoText(errno));
  return Status::ok();
}

Status V4l2Source::selectDvTimings() {
  v4l2_dv_timings chosen{};
  bool found = false;
  if (options_.dvTimingsIndex >= 0) {
    v4l2_enum_dv_timings e{};
    e.index = static_cast<std::uint32_t>(options_.dvTimingsIndex);
    if (xioctl(fd_, VIDIOC_ENUM_DV_TIMINGS, &e) != 0) {
      return Status::error("dv_timings_index " + std::to_string(options_.dvTimingsIndex) +
                           ": VIDIOC_ENUM_DV_TIMINGS failed: " + errnoText(errno) +
                           (errno == ENODATA ? " (the current input has no DV timings)" : ""));
    }
    chosen = e.timings;
    found = true;
  } else {
    for (std::uint32_t i = 0;; ++i) {
      v4l2_enum_dv_timings e{};
      e.index = i;
      if (xioctl(fd_, VIDIOC_ENUM_DV_TIMINGS, &e) != 0) {
        if (i == 0) {
          return Status::error("dv timings: VIDIOC_ENUM_DV_TIMINGS failed: " + errnoText(errno) +
                               (errno == ENODATA ? " (the current input has no DV timings)" : ""));
        }
        break;
      }
      const v4l2_bt_timings& bt = e.timings.bt;
      if (e.timings.type != V4L2_DV_BT_656_1120 || bt.interlaced != 0) continue;
      if (bt.width != static_cast<std::uint32_t>(options_.dvWidth) ||
          bt.height != static_cast<std::uint32_t>(options_.dvHeight)) {
        continue;
      }
      if (options_.dvFps > 0 && std::fabs(dvFps(bt) - options_.dvFps) > 0.5) continue;
      chosen = e.timings;
      found = true;
      break;
    }
    if (!found) {
      return Status::error("dv timings: none of " + std::to_string(options_.dvWidth) + "x" +
                           std::to_string(options_.dvHeight) + "p" +
                           (options_.dvFps > 0 ? std::to_string(options_.dvFps) : "*") +
                           " among those the device enumerates");
    }
  }
  if (xioctl(fd_, VIDIOC_S_DV_TIMINGS, &chosen) != 0) {
    return Status::error("dv timings " + std::to_string(chosen.bt.width) + "x" +
                         std::to_string(chosen.bt.height) +
                         ": VIDIOC_S_DV_TIMINGS failed: " + errnoText(errno));
  }
  const double fps = dvFps(chosen.bt);
  if (fps > 0) periodNs_ = static_cast<std::int64_t>(std::llround(1e9 / fps));
  return Status::ok();
}

Status V4l2Source::mapBuffers() {
  v4l2_requestbuffers req{};
  req.count = static_cast<std::uint32_t>(options_.bufferCount);
  req.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
  req.memory = V4L2_MEMORY_MMAP;
  if (xioctl(fd_, VIDIOC_REQBUFS, &req) != 0) {
    return Status::error(name() + ": buffer_count " + std::to_string(options_.bufferCount) +
                         ": VIDIOC_REQBUFS failed: " + errnoText(errno));
  }
  if (req.count < 2) {
    return Status::error(name() + ": the driver granted only " + std::to_string(req.count) +
                         " buffer(s), at least 2 are needed");
  }
  buffers_.resize(req.count);
  for (std::uint32_t i = 0; i < req.count; ++i) {
    v4l2_buffer buf{};
    buf.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    buf.memory = V4L2_MEMORY_MMAP;
    buf.index = i;
    if (xioctl(fd_, VIDIOC_QUERYBUF, &buf) != 0) {
      return Status::error(name() + ": VIDIOC_QUERYBUF " + std::to_string(i) + ": " +
                           errnoText(errno));
    }
    void* p = mmap(nullptr, buf.length, PROT_READ | PROT_WRITE, MAP_SHARED, fd_, buf.m.offset);
    if (p == MAP_FAILED) {
      return Status::error(name() + ": mmap of buffer " + std::to_string(i) + ": " +
                           errnoText(errno));
    }
    buffers_[i] = {p, buf.length};
    if (xioctl(fd_, VIDIOC_QBUF, &buf) != 0) {
      return Status::error(name() + ": VIDIOC_QBUF " + std::to_string(i) + ": " + errnoText(errno));
    }
  }
  return Status::ok();
}

void V4l2Source::unmapBuffers() {
  for (auto& b : buffers_) {
    if (b.data != nullptr) munmap(b.data, b.length);
  }
  buffers_.clear();
  v4l2_requestbuffers req{};
  req.count = 0;
  req.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
  req.memory = V4L2_MEMORY_MMAP;
  xioctl(fd_, VIDIOC_REQBUFS, &req);  // frees the driver's buffers; may fail harmlessly
}

Status V4l2Source::start(FrameSink& sink) {
  if (fd_ < 0) return Status::error(name() + ": start() before open()");
  if (running_) return Status::error(name() + ": already running");
  Status s = mapBuffers();
  if (!s) {
    unmapBuffers();
    return s;
  }
  haveSequence_ = false;
  sawFrame_.store(false, std::memory_order_relaxed);
  std::uint64_t drain = 0;
  [[maybe_unused]] auto n = ::read(stopFd_, &drain, sizeof drain);  // clear an old stop
  realtimeOffsetNs_ = measureRealtimeOffset();
  int type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
  if (xioctl(fd_, VIDIOC_STREAMON, &type) != 0) {
    const int err = errno;
    unmapBuffers();
    return Status::error(name() + ": VIDIOC_STREAMON: " + errnoText(err));
  }
  running_ = true;
  thread_ = std::thread([this, &sink] {
    applyRealtime(ThreadRole::kCapture);  // the config's realtime.capture, if any
    run(&sink);
  });
  return Status::ok();
}

void V4l2Source::stop() {
  if (!running_) return;
  const std::uint64_t one = 1;
  [[maybe_unused]] auto n = ::write(stopFd_, &one, sizeof one);
  if (thread_.joinable()) thread_.join();
  int type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
  xioctl(fd_, VIDIOC_STREAMOFF, &type);
  unmapBuffers();
  running_ = false;
}

void V4l2Source::run(FrameSink* sink) {
  pollfd fds[2] = {{fd_, POLLIN, 0}, {stopFd_, POLLIN, 0}};
  for (;;) {
    const int rc = ::poll(fds, 2, options_.pollTimeoutMs);
    if (rc == 0) {
      pollTimeouts_.fetch_add(1, std::memory_order_relaxed);
      continue;
    }
    if (rc < 0) {
      if (errno == EINTR) continue;
      sink->endOfStream(name() + ": poll: " + errnoText(errno), true);
      return;
    }
    if ((fds[1].revents & POLLIN) != 0) return;
    if ((fds[0].revents & (POLLERR | POLLHUP | POLLNVAL)) != 0 && (fds[0].revents & POLLIN) == 0) {
      // An unregistered video node (unplugged, driver unbound) polls as
      // POLLERR | POLLHUP; a stream the driver stopped on error as POLLERR.
      sink->endOfStream(name() + ((fds[0].revents & POLLHUP) != 0
                                      ? ": the device is gone (disconnected or unbound)"
                                      : ": the device stopped the stream on an error"),
                        true);
      return;
    }
    // Drain every filled buffer, requeueing each at once.
    for (;;) {
      v4l2_buffer buf{};
      buf.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
      buf.memory = V4L2_MEMORY_MMAP;
      if (xioctl(fd_, VIDIOC_DQBUF, &buf) != 0) {
        if (errno == EAGAIN) break;
        if (errno == EIO) {  // a transient device problem: the buffer is lost to us
          incomplete_.fetch_add(1, std::memory_order_relaxed);
          break;
        }
        const int err = errno;
        sink->endOfStream(name() + ": VIDIOC_DQBUF: " + errnoText(err) +
                              (err == ENODEV ? " (the device is gone)" : ""),
                          true);
        return;
      }
      handleBuffer(*sink, buf);
      if (xioctl(fd_, VIDIOC_QBUF, &buf) != 0) {
        sink->endOfStream(name() + ": VIDIOC_QBUF: " + errnoText(errno), true);
        return;
      }
    }
  }
}

void V4l2Source::handleBuffer(FrameSink& sink, const v4l2_buffer& buf) {
  const std::int64_t hostMono = monotonicNs();
  const std::int64_t hostReal = realtimeNs();

  // Sequence numbers are 32-bit and may wrap: count the gap modulo 2^32. A
  // number that does not advance (a driver that fills two buffers within one
  // frame slot, as vivid does on a late tick) is counted, not taken as a gap.
  if (haveSequence_) {
    const std::uint32_t gap = buf.sequence - lastSequence_ - 1u;
    if (gap >= 0x80000000u) {
      sequenceRepeats_.fetch_add(1, std::memory_order_relaxed);
    } else if (gap != 0) {
      droppedSequenceGap_.fetch_add(gap, std::memory_order_relaxed);
    }
  }
  haveSequence_ = true;
  lastSequence_ = buf.sequence;

  const std::uint32_t clock = buf.flags & V4L2_BUF_FLAG_TIMESTAMP_MASK;
  const bool monotonicStamp = clock == V4L2_BUF_FLAG_TIMESTAMP_MONOTONIC;
  if (monotonicStamp) {
    tsMonotonic_.fetch_add(1, std::memory_order_relaxed);
  } else if (clock == V4L2_BUF_FLAG_TIMESTAMP_COPY) {
    tsCopy_.fetch_add(1, std::memory_order_relaxed);
  } else {
    tsUnknown_.fetch_add(1, std::memory_order_relaxed);
  }
  if ((buf.flags & V4L2_BUF_FLAG_TSTAMP_SRC_MASK) == V4L2_BUF_FLAG_TSTAMP_SRC_SOE) {
    tsStartOfExposure_.fetch_add(1, std::memory_order_relaxed);
  } else {
    tsEndOfFrame_.fetch_add(1, std::memory_order_relaxed);
  }
  lastFlags_.store(buf.flags, std::memory_order_relaxed);
  sawFrame_.store(true, std::memory_order_release);

  if ((buf.flags & V4L2_BUF_FLAG_ERROR) != 0 || buf.index >= buffers_.size()) {
    incomplete_.fetch_add(1, std::memory_order_relaxed);
    return;
  }
  Frame* frame = sink.acquire();
  if (frame == nullptr) {
    droppedNoBuffer_.fetch_add(1, std::memory_order_relaxed);
    return;
  }
  const Buffer& b = buffers_[buf.index];
  const std::size_t used = buf.bytesused <= b.length ? buf.bytesused : b.length;
  if (!unpackImage(options_.pixelFormat, static_cast<const std::uint8_t*>(b.data), used,
                   bytesPerLine_, frame->image)) {
    incomplete_.fetch_add(1, std::memory_order_relaxed);
    sink.discard(frame);
    return;
  }

  const std::int64_t deviceNs = static_cast<std::int64_t>(buf.timestamp.tv_sec) * kNsPerSecond +
                                static_cast<std::int64_t>(buf.timestamp.tv_usec) * 1000;
  // The frame's instant on CLOCK_MONOTONIC: the driver's stamp when it is one.
  const std::int64_t frameMono = monotonicStamp ? deviceNs : hostMono;

  FrameInfo& info = frame->info;
  info.camera = options_.camera;
  info.sequence = buf.sequence;
  info.deviceTimestampNs = deviceNs;
  info.hostMonotonicNs = hostMono;
  info.hostRealtimeNs = hostReal;
  info.timestampNs = monotonicStamp ? deviceNs + realtimeOffsetNs_ : hostReal;
  const TriggerEvent edge = options_.triggers != nullptr
                                ? options_.triggers->closest(frameMono + options_.triggerOffsetNs,
                                                             options_.triggerToleranceNs)
                                : TriggerEvent{};
  info.triggerId = edge.id;
  // The capture time: the trigger edge that exposed the frame, else the
  // driver's stamp (or the receipt).
  info.captureNs = edge.id >= 0 ? edge.monotonicNs : frameMono;
  info.status = FrameStatus::kOk;
  frames_.fetch_add(1, std::memory_order_relaxed);
  sink.deliver(frame);
}

std::string V4l2Source::timestampClock() const {
  if (!sawFrame_.load(std::memory_order_acquire)) return "";
  switch (lastFlags_.load(std::memory_order_relaxed) & V4L2_BUF_FLAG_TIMESTAMP_MASK) {
    case V4L2_BUF_FLAG_TIMESTAMP_MONOTONIC:
      return "monotonic";
    case V4L2_BUF_FLAG_TIMESTAMP_COPY:
      return "copy";
    default:
      return "unknown";
  }
}

std::string V4l2Source::timestampSource() const {
  if (!sawFrame_.load(std::memory_order_acquire)) return "";
  return (lastFlags_.load(std::memory_order_relaxed) & V4L2_BUF_FLAG_TSTAMP_SRC_MASK) ==
                 V4L2_BUF_FLAG_TSTAMP_SRC_SOE
             ? "start_of_exposure"
             : "end_of_frame";
}

SourceCounters V4l2Source::counters() const {
  auto get = [](const std::atomic<std::uint64_t>& a) { return a.load(std::memory_order_relaxed); };
  return {
      {"frames", get(frames_)},
      {"dropped_sequence_gap", get(droppedSequenceGap_)},
      {"sequence_repeats", get(sequenceRepeats_)},
      {"incomplete", get(incomplete_)},
      {"poll_timeouts", get(pollTimeouts_)},
      {"dropped_no_buffer", get(droppedNoBuffer_)},
      {"timestamp_monotonic", get(tsMonotonic_)},
      {"timestamp_copy", get(tsCopy_)},
      {"timestamp_unknown", get(tsUnknown_)},
      {"timestamp_start_of_exposure", get(tsStartOfExposure_)},
      {"timestamp_end_of_frame", get(tsEndOfFrame_)},
  };
}

}  // namespace alignd
