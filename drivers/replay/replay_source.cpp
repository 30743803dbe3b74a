#include "drivers/replay/replay_source.h"

#include "daemon/core/realtime.h"

#include <fcntl.h>
#include <pthread.h>
#include <time.h>
#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <charconv>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <string_view>
#include <system_error>
#include <utility>

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "daemon/core/clock.h"
#include "drivers/replay/pgm_reader.h"
#include "drivers/replay/replay_decoder.h"

namespace alignd {

namespace fs = std::filesystem;

namespace {

constexpr double kDefaultFps = 5.0;

bool isImageFile(const fs::path& p) {
  const std::string name = p.filename().string();
  if (name.empty() || name[0] == '.') return false;  // hidden and temporary files
  std::string ext = p.extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return ext == ".png" || ext == ".tif" || ext == ".tiff" || ext == ".pgm" || ext == ".ppm" ||
         ext == ".pnm";
}

const char* depthName(int depth) {
  switch (depth) {
    case CV_8U:
      return "8U";
    case CV_8S:
      return "8S";
    case CV_16U:
      return "16U";
    case CV_16S:
      return "16S";
    case CV_32S:
      return "32S";
    case CV_32F:
      return "32F";
    case CV_64F:
      return "64F";
    default:
      return "unknown";
  }
}

std::string_view trim(std::string_view s) {
  while (!s.empty() && (s.front() == ' ' || s.front() == '\t')) s.remove_prefix(1);
  while (!s.empty() && (s.back() == ' ' || s.back() == '\t' || s.back() == '\r')) {
    s.remove_suffix(1);
  }
  return s;
}

std::vector<std::string_view> splitCsv(std::string_view line) {
  std::vector<std::string_view> fields;
  std::size_t from = 0;
  for (;;) {
    const std::size_t comma = line.find(',', from);
    fields.push_back(
        trim(line.substr(from, comma == std::string_view::npos ? line.npos : comma - from)));
    if (comma == std::string_view::npos) break;
    from = comma + 1;
  }
  return fields;
}

// Reads the `timestamp_ns` column of a timestamps CSV (header row first).
Result<std::vector<std::int64_t>> readTimestampsCsv(const fs::path& path) {
  std::ifstream in(path);
  if (!in) {
    return Status::error("timestamps '" + path.string() +
                         "': cannot open: " + std::generic_category().message(errno));
  }
  std::string line;
  int lineNo = 0;
  int column = -1;
  while (column < 0 && std::getline(in, line)) {
    ++lineNo;
    if (trim(line).empty()) continue;
    const auto fields = splitCsv(line);
    for (std::size_t i = 0; i < fields.size(); ++i) {
      if (fields[i] == "timestamp_ns") column = static_cast<int>(i);
    }
    if (column < 0) {
      return Status::error("timestamps '" + path.string() + "' line " + std::to_string(lineNo) +
                           ": the header has no column 'timestamp_ns' (header: '" + line + "')");
    }
  }
  if (column < 0) return Status::error("timestamps '" + path.string() + "': the file is empty");
  std::vector<std::int64_t> out;
  while (std::getline(in, line)) {
    ++lineNo;
    if (trim(line).empty()) continue;
    const auto fields = splitCsv(line);
    const std::string where =
        "timestamps '" + path.string() + "' line " + std::to_string(lineNo) + ": ";
    if (fields.size() <= static_cast<std::size_t>(column)) {
      return Status::error(where + "no field 'timestamp_ns' (" + std::to_string(fields.size()) +
                           " fields)");
    }
    const std::string_view f = fields[static_cast<std::size_t>(column)];
    std::int64_t v = 0;
    const auto [end, ec] = std::from_chars(f.data(), f.data() + f.size(), v);
    if (ec != std::errc() || end != f.data() + f.size() || f.empty()) {
      return Status::error(where + "timestamp_ns '" + std::string(f) +
                           "' is not an integer number of nanoseconds");
    }
    if (!out.empty() && v < out.back()) {
      return Status::error(where + "timestamp_ns " + std::to_string(v) +
                           " is earlier than the previous row's " + std::to_string(out.back()));
    }
    out.push_back(v);
  }
  return out;
}

bool hasPgmExtension(const fs::path& p) {
  std::string ext = p.extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return ext == ".pgm";
}

}  // namespace

// Decoder state of one recording: either a video or a sorted file list. Binary
// PGM is read here; video and every other image format go through the replay
// decoder module, loaded the first time such an input comes.
struct ReplaySource::Impl {
  bool isVideo = false;
  std::vector<fs::path> files;
  const ReplayDecodeModule* decoder = nullptr;  // loaded by loadDecoder(); never unloaded
  ReplayDecodeModule::Video video;
  ReplayDecodeModule::ImageDecoder imageDecoder;
  PgmReader pgm;
  cv::Mat pgmFrame;  // owned, allocated once: PGM frames are read into it
  cv::Mat otherPgm;  // a PGM of another size than the first (read only to say so)
  // The frame read ahead (as decoded: mono, BGR or BGRA): pgmFrame, or a header
  // onto the decoder module's memory (valid until its next read).
  cv::Mat decoded;
  std::string why;                       // why the last decodeFile() failed: "is truncated (...)"
  bool firstPending = false;             // video: frame 0 was read by open() and sits in `decoded`
  std::vector<std::int64_t> timestamps;  // empty: none recorded
  fs::path timestampsFile;
  std::int64_t epochNs = 0;
  std::string label;  // "replay '<path>'" for messages

  Status loadDecoder() {
    if (decoder != nullptr) return Status::ok();
    auto m = ReplayDecodeModule::load();
    if (!m) return m.status();
    decoder = m.value();
    return Status::ok();
  }

  // Decodes image `file` into `decoded`; false with `why` set when it cannot.
  // `size`/`type`: those of the first frame (empty/-1 for the first frame itself).
  bool decodeFile(const fs::path& file, cv::Size size, int type) {
    switch (pgm.open(file.c_str())) {
      case PgmReader::Kind::kPgm: {
        cv::Mat* into = &pgmFrame;
        const cv::Size got(pgm.width(), pgm.height());
        if (type < 0 || (pgmFrame.empty() && got == size && pgm.cvType() == type)) {
          pgmFrame.create(got, pgm.cvType());  // once: the first PGM of the recording
        } else if (got != size || pgm.cvType() != type) {
          otherPgm.create(got, pgm.cvType());  // the stream ends on it: size mismatch
          into = &otherPgm;
        }
        if (!pgm.readInto(*into)) {
          why = pgm.error();
          return false;
        }
        decoded = *into;
        return true;
      }
      case PgmReader::Kind::kBad:
        why = pgm.error();
        return false;
      case PgmReader::Kind::kNotPnm:
        if (hasPgmExtension(file)) {
          why = "is not a PGM image (it does not begin with a Netpbm magic number)";
          return false;
        }
        break;
      case PgmReader::Kind::kOtherPnm:
        break;
    }
    if (Status s = loadDecoder(); !s) {
      why = "is not a binary PGM, and " + s.message();
      return false;
    }
    if (!imageDecoder) imageDecoder = decoder->makeImageDecoder();
    if (!imageDecoder) {
      why = "cannot be decoded: out of memory for the image decoder";
      return false;
    }
    if (!decoder->decodeImage(imageDecoder, file.c_str(), decoded)) {
      why = "is missing, not an image or corrupt";
      return false;
    }
    return true;
  }
};

ReplaySource::ReplaySource(ReplayOptions options)
    : options_(std::move(options)), impl_(std::make_unique<Impl>()) {}

ReplaySource::~ReplaySource() {
  stop();
}

std::string ReplaySource::name() const {
  return "replay:" + options_.path;
}

SourceCounters ReplaySource::counters() const {
  return {{"frames", framesRead_.load(std::memory_order_relaxed)},
          {"dropped_no_buffer", droppedNoBuffer_.load(std::memory_order_relaxed)},
          {"read_errors", readErrors_.load(std::memory_order_relaxed)}};
}

Status ReplaySource::open() {
  if (state_ == State::kRunning) {
    return Status::error("replay '" + options_.path + "': open() while running");
  }
  impl_ = std::make_unique<Impl>();
  Impl& im = *impl_;
  im.label = "replay '" + options_.path + "'";
  if (options_.path.empty()) {
    return Status::error("replay camera " + std::to_string(options_.camera) + ": no path given");
  }
  if (options_.rateFps < 0.0 || !std::isfinite(options_.rateFps)) {
    return Status::error(im.label + ": rate_fps must be >= 0, not " +
                         std::to_string(options_.rateFps));
  }
  if (options_.loops < 1) {
    return Status::error(im.label + ": loops must be >= 1, not " + std::to_string(options_.loops));
  }
  const fs::path path(options_.path);
  std::error_code ec;
  const auto st = fs::status(path, ec);
  if (ec || !fs::exists(st)) {
    return Status::error(im.label + ": does not exist" + (ec ? " (" + ec.message() + ")" : ""));
  }

  double videoFps = 0.0;
  fs::path defaultCsv;
  std::string firstName;
  if (!options_.files.empty()) {
    // Given in play order (e.g. the raw frames an index names).
    im.isVideo = false;
    im.files.assign(options_.files.begin(), options_.files.end());
    frameCount_ = static_cast<std::int64_t>(im.files.size());
    firstName = im.files[0].string();
    if (!im.decodeFile(im.files[0], {}, -1)) im.decoded.release();
  } else if (fs::is_directory(st)) {
    im.isVideo = false;
    for (fs::directory_iterator it(path, ec), end; !ec && it != end; it.increment(ec)) {
      if (it->is_regular_file(ec) && isImageFile(it->path())) im.files.push_back(it->path());
    }
    if (ec) return Status::error(im.label + ": cannot list the directory: " + ec.message());
    if (im.files.empty()) {
      return Status::error(
          im.label + ": no image files (.png, .tif, .tiff, .pgm, .ppm, .pnm) in the directory");
    }
    // Byte-wise name order: predictable, locale-independent (zero-padded names sort right).
    std::sort(im.files.begin(), im.files.end(), [](const fs::path& a, const fs::path& b) {
      return a.filename().string() < b.filename().string();
    });
    frameCount_ = static_cast<std::int64_t>(im.files.size());
    firstName = im.files[0].string();
    if (!im.decodeFile(im.files[0], {}, -1)) im.decoded.release();
    defaultCsv = path / "timestamps.csv";
  } else {
    im.isVideo = true;
    if (Status s = im.loadDecoder(); !s) return Status::error(im.label + ": " + s.message());
    auto video = im.decoder->openVideo(options_.path);
    if (!video) return Status::error(im.label + ": " + video.message());
    im.video = std::move(video).value();
    im.decoder->videoInfo(im.video, &videoFps, &frameCount_);
    if (!std::isfinite(videoFps) || videoFps <= 0.0 || videoFps > 10000.0) videoFps = 0.0;
    firstName = "frame 0";
    im.why = "not a readable image or corrupt";
    if (!im.decoder->readVideo(im.video, im.decoded)) im.decoded.release();
    im.firstPending = true;
    defaultCsv = fs::path(options_.path + ".csv");
  }

  if (im.decoded.empty()) {
    return Status::error(im.label + ": cannot read the first frame ('" + firstName +
                         "'): " + (im.why.empty() ? "not a readable image or corrupt" : im.why));
  }
  const int depth = im.decoded.depth();
  if (depth != CV_8U && depth != CV_16U) {
    return Status::error(im.label + ": the first frame ('" + firstName + "') has depth " +
                         depthName(depth) + "; only 8-bit and 16-bit images are supported");
  }
  const int ch = im.decoded.channels();
  if (ch != 1 && ch != 3 && ch != 4) {
    return Status::error(im.label + ": the first frame ('" + firstName + "') has " +
                         std::to_string(ch) + " channels; 1, 3 or 4 are supported");
  }
  size_ = im.decoded.size();
  type_ = CV_MAKETYPE(depth, 1);

  // Timestamps: an explicit file must exist; the default one is optional.
  fs::path csv;
  if (!options_.timestamps.empty()) {
    if (static_cast<std::int64_t>(options_.timestamps.size()) != frameCount_) {
      return Status::error(im.label + ": " + std::to_string(options_.timestamps.size()) +
                           " timestamps given for " + std::to_string(frameCount_) + " frames");
    }
    im.timestamps = options_.timestamps;
    im.timestampsFile = "(given)";
  } else if (!options_.timestampsPath.empty()) {
    csv = options_.timestampsPath;
    if (!fs::exists(csv, ec)) {
      return Status::error(im.label + ": timestamps file '" + csv.string() + "' does not exist");
    }
  } else if (fs::exists(defaultCsv, ec)) {
    csv = defaultCsv;
  }
  if (!csv.empty()) {
    auto ts = readTimestampsCsv(csv);
    if (!ts) return ts.status();
    im.timestamps = std::move(ts).value();
    im.timestampsFile = csv;
    if (frameCount_ >= 0 && static_cast<std::int64_t>(im.timestamps.size()) < frameCount_) {
      return Status::error(
          "timestamps '" + csv.string() + "': " + std::to_string(im.timestamps.size()) +
          " rows for " + std::to_string(frameCount_) + " frames of '" + options_.path +
          "' (the rows end before line " + std::to_string(im.timestamps.size() + 2) + ")");
    }
    // Rows are matched to images by position: with one image missing, every
    // later frame would carry the next one's timestamp and pair wrongly.
    if (!im.isVideo && static_cast<std::int64_t>(im.timestamps.size()) > frameCount_) {
      return Status::error("timestamps '" + csv.string() +
                           "': " + std::to_string(im.timestamps.size()) + " rows for " +
                           std::to_string(frameCount_) + " images in '" + options_.path +
                           "' (an image is missing, or the file is of another recording)");
    }
    if (im.timestamps.empty()) {
      return Status::error("timestamps '" + csv.string() + "': no rows after the header");
    }
  }

  // Nominal period: an explicit rate wins, then the recorded timestamps, then
  // the video's frame rate, then 5 FPS.
  const std::size_t n =
      frameCount_ >= 0
          ? std::min<std::size_t>(im.timestamps.size(), static_cast<std::size_t>(frameCount_))
          : im.timestamps.size();
  if (options_.rateFps > 0.0) {
    periodNs_ = std::llround(1e9 / options_.rateFps);
  } else if (n >= 2 && im.timestamps[n - 1] > im.timestamps[0]) {
    periodNs_ = (im.timestamps[n - 1] - im.timestamps[0]) / static_cast<std::int64_t>(n - 1);
  } else if (videoFps > 0.0) {
    periodNs_ = std::llround(1e9 / videoFps);
  } else {
    periodNs_ = std::llround(1e9 / kDefaultFps);
  }
  im.epochNs = options_.epochRealtimeNs != 0 ? options_.epochRealtimeNs : realtimeNs();
  state_ = State::kOpened;
  return Status::ok();
}

Status ReplaySource::start(FrameSink& sink) {
  if (state_ != State::kOpened) {
    return Status::error("replay '" + options_.path + "': start() needs a successful open() " +
                         (state_ == State::kRunning ? "(already running)" : "first"));
  }
  stopRequested_.store(false, std::memory_order_relaxed);
  thread_ = std::thread([this, s = &sink] {
    pthread_setname_np(pthread_self(), "alignd-replay");
    applyRealtime(ThreadRole::kCapture);  // the config's realtime.capture, if any
    run(s);
  });
  state_ = State::kRunning;
  return Status::ok();
}

void ReplaySource::stop() {
  if (state_ != State::kRunning) return;
  stopRequested_.store(true, std::memory_order_release);
  stopWake_.notify();
  if (thread_.joinable()) thread_.join();
  state_ = State::kStopped;
}

bool ReplaySource::sleepUntil(std::int64_t deadlineMonoNs) const {
  for (;;) {
    const std::uint32_t seen = stopWake_.epoch();  // before looking at the flag
    if (stopRequested_.load(std::memory_order_acquire)) return false;
    const std::int64_t now = monotonicNs();
    if (now >= deadlineMonoNs) return true;
    // Absolute deadlines: oversleeping one frame does not shift the next. A
    // timeout, stop()'s notify or a signal ends the wait; the loop re-checks.
    stopWake_.waitFor(seen, std::chrono::nanoseconds(deadlineMonoNs - now));
  }
}

void ReplaySource::run(FrameSink* sink) {
  Impl& im = *impl_;
  const std::int64_t startMono = monotonicNs();
  const bool paceByTimestamps = options_.rateFps <= 0.0 && !im.timestamps.empty();
  std::uint64_t delivered = 0;
  auto endWith = [&](const std::string& reason, bool error) {
    if (error) readErrors_.fetch_add(1, std::memory_order_relaxed);
    sink->endOfStream(reason, error);
  };
  const std::string ofCount = frameCount_ >= 0 ? " of " + std::to_string(frameCount_) : "";
  // Looping (options_.loops): i counts frames over every pass, k within the
  // current pass; each pass's recorded timestamps are shifted past the last one.
  int pass = 0;
  std::int64_t k = 0;
  std::int64_t loopOffsetNs = 0;
  std::int64_t lastRecordedTs = 0;
  auto nextPass = [&] {
    ++pass;
    k = 0;
    if (!im.timestamps.empty()) loopOffsetNs += lastRecordedTs - im.timestamps[0] + periodNs_;
  };
  auto ended = [&](std::int64_t frames) {
    return im.label + ": end of recording after " + std::to_string(frames) + " frames" +
           (options_.loops > 1 ? " (" + std::to_string(options_.loops) + " loops)" : "");
  };

  for (std::int64_t i = 0;; ++i, ++k) {
    if (stopRequested_.load(std::memory_order_acquire)) return;

    // 1. Read and decode frame k ahead of its delivery time. The file name is
    // only formatted for a message (a string per frame would allocate).
    auto fileName = [&] {
      return im.isVideo ? "frame " + std::to_string(k)
                        : im.files[static_cast<std::size_t>(k)].string();
    };
    bool haveFrame = false;
    if (im.isVideo) {
      if (im.firstPending) {
        im.firstPending = false;
        haveFrame = !im.decoded.empty();
      } else {
        haveFrame = im.decoder->readVideo(im.video, im.decoded) && !im.decoded.empty();
      }
      if (!haveFrame && k > 0 && (frameCount_ < 0 || k >= frameCount_) &&
          pass + 1 < options_.loops) {
        nextPass();            // play the video again from its first frame
        im.decoded.release();  // a header onto the video about to be closed
        auto again = im.decoder->openVideo(options_.path);
        if (again) im.video = std::move(again).value();
        haveFrame =
            again.isOk() && im.decoder->readVideo(im.video, im.decoded) && !im.decoded.empty();
        if (!haveFrame) {
          endWith(
              im.label + ": cannot read its first frame again for loop " + std::to_string(pass + 1),
              true);
          return;
        }
      }
      if (!haveFrame) {
        if (frameCount_ < 0 || k >= frameCount_) {
          endWith(ended(i), false);
        } else {
          endWith(im.label + ": frame " + std::to_string(k) + ofCount +
                      " unreadable (truncated video?)",
                  true);
        }
        return;
      }
    } else {
      if (k >= frameCount_) {
        if (pass + 1 >= options_.loops) {
          endWith(ended(i), false);
          return;
        }
        nextPass();
      }
      // Frame 0: decoded by open(). A PGM is read into the same buffer each time.
      if (i > 0 && !im.decodeFile(im.files[static_cast<std::size_t>(k)], size_, type_)) {
        endWith(im.label + ": frame " + std::to_string(k) + ofCount + " unreadable: '" +
                    fileName() + "' " + im.why,
                true);
        return;
      }
    }
    const int ch = im.decoded.channels();
    if (im.decoded.size() != size_ || CV_MAKETYPE(im.decoded.depth(), 1) != type_ ||
        (ch != 1 && ch != 3 && ch != 4)) {
      endWith(im.label + ": frame " + std::to_string(k) + " ('" + fileName() + "') is " +
                  std::to_string(im.decoded.cols) + "x" + std::to_string(im.decoded.rows) + " " +
                  depthName(im.decoded.depth()) + "x" + std::to_string(ch) +
                  ", unlike the first frame (" + std::to_string(size_.width) + "x" +
                  std::to_string(size_.height) + " " + depthName(CV_MAT_DEPTH(type_)) + ")",
              true);
      return;
    }
    std::int64_t timestamp = 0;
    if (!im.timestamps.empty()) {
      if (static_cast<std::size_t>(k) >= im.timestamps.size()) {
        endWith("timestamps '" + im.timestampsFile.string() + "': no row for frame " +
                    std::to_string(k) + " of '" + options_.path + "'",
                true);
        return;
      }
      lastRecordedTs = im.timestamps[static_cast<std::size_t>(k)];
      timestamp = lastRecordedTs + loopOffsetNs;
    } else {
      timestamp = im.epochNs + i * periodNs_;
    }

    // 2. Wait for its time (recorded pace) or not at all (fast).
    if (!options_.fast) {
      const std::int64_t offset = paceByTimestamps ? timestamp - im.timestamps[0] : i * periodNs_;
      if (!sleepUntil(startMono + offset)) return;
    }

    // 3. Hand it off in a pool frame.
    Frame* f = sink->acquire();
    if (f == nullptr) {
      if (options_.fast) {
        // A blocking sink gives nullptr only when the pipeline stops.
        if (!stopRequested_.load(std::memory_order_acquire)) {
          endWith(im.label + ": the pipeline stopped taking frames after " +
                      std::to_string(delivered) + " frames",
                  false);
        }
        return;
      }
      droppedNoBuffer_.fetch_add(1, std::memory_order_relaxed);
      continue;
    }
    // The pool's memory is fixed: convert into it, never reassign the header.
    if (f->image.size() != size_ || f->image.type() != type_ || f->image.empty()) {
      sink->discard(f);
      endWith(im.label + ": the sink's frame is " + std::to_string(f->image.cols) + "x" +
                  std::to_string(f->image.rows) + " type " + std::to_string(f->image.type()) +
                  ", the recording " + std::to_string(size_.width) + "x" +
                  std::to_string(size_.height) + " type " + std::to_string(type_),
              true);
      return;
    }
    if (ch == 1) {
      im.decoded.copyTo(f->image);
    } else {
      // Video frames arrive as BGR with B = G = R for mono recordings; the grey
      // conversion weights sum to one, so it returns the luma exactly.
      cv::cvtColor(im.decoded, f->image, ch == 3 ? cv::COLOR_BGR2GRAY : cv::COLOR_BGRA2GRAY);
    }
    f->info.camera = options_.camera;
    f->info.sequence = static_cast<std::uint64_t>(i);
    f->info.timestampNs = timestamp;
    f->info.deviceTimestampNs = timestamp;
    // The recording's clock is the capture clock: a replay's pairing, tracking
    // and pose lookup do not depend on when (or how fast) it is played.
    f->info.captureNs = timestamp;
    f->info.triggerId = -1;
    f->info.status = FrameStatus::kOk;
    f->info.hostMonotonicNs = monotonicNs();
    f->info.hostRealtimeNs = realtimeNs();
    framesRead_.fetch_add(1, std::memory_order_relaxed);
    ++delivered;
    sink->deliver(f);
  }
}

}  // namespace alignd
