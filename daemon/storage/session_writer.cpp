#include "daemon/storage/session_writer.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <sys/statvfs.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <bit>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <ctime>
#include <fstream>
#include <sstream>
#include <string_view>
#include <system_error>
#include <utility>

#include <spdlog/spdlog.h>

#include <opencv2/imgproc.hpp>

#include "daemon/core/clock.h"
#include "daemon/storage/png_encoder.h"
#include "daemon/storage/tiff_encoder.h"

namespace alignd {

namespace fs = std::filesystem;

const char* toString(ImageFormat format) {
  switch (format) {
    case ImageFormat::kPgm:
      return "pgm";
    case ImageFormat::kTiff:
      return "tiff";
    case ImageFormat::kPng:
      return "png";
  }
  return "unknown";
}

Result<ImageFormat> parseImageFormat(const std::string& text) {
  if (text == "pgm") return ImageFormat::kPgm;
  if (text == "tiff" || text == "tif") return ImageFormat::kTiff;
  if (text == "png") return ImageFormat::kPng;
  return Status::error("image format '" + text + "' is not one of pgm, tiff, png");
}

const char* toString(FsyncPolicy policy) {
  switch (policy) {
    case FsyncPolicy::kNone:
      return "none";
    case FsyncPolicy::kIndex:
      return "index";
    case FsyncPolicy::kEveryFrame:
      return "every_frame";
  }
  return "unknown";
}

Result<FsyncPolicy> parseFsyncPolicy(const std::string& text) {
  if (text == "none") return FsyncPolicy::kNone;
  if (text == "index") return FsyncPolicy::kIndex;
  if (text == "every_frame") return FsyncPolicy::kEveryFrame;
  return Status::error("fsync policy '" + text + "' is not one of none, index, every_frame");
}

const char* toString(StorageState state) {
  switch (state) {
    case StorageState::kWriting:
      return "writing";
    case StorageState::kFull:
      return "storage_full";
    case StorageState::kError:
      return "error";
    case StorageState::kClosed:
      return "closed";
  }
  return "unknown";
}

namespace {

const char* extensionOf(ImageFormat format) {
  switch (format) {
    case ImageFormat::kPgm:
      return "pgm";
    case ImageFormat::kTiff:
      return "tif";
    case ImageFormat::kPng:
      return "png";
  }
  return "bin";
}

// "No space left on device (ENOSPC)": the text for a person, the name for grep.
std::string errnoText(int err) {
  const char* name = strerrorname_np(err);
  return std::string(std::strerror(err)) + " (" + (name != nullptr ? name : "?") + ")";
}

// Writes all of [data, data + size) to fd; 0 or the errno.
int writeAll(int fd, const void* data, std::size_t size) {
  const auto* p = static_cast<const std::uint8_t*>(data);
  while (size > 0) {
    const ssize_t n = ::write(fd, p, size);
    if (n < 0) {
      if (errno == EINTR) continue;
      return errno;
    }
    if (n == 0) return EIO;
    p += n;
    size -= static_cast<std::size_t>(n);
  }
  return 0;
}

std::string utcStamp() {
  const std::time_t now = std::time(nullptr);
  std::tm tm{};
  gmtime_r(&now, &tm);
  char buf[32];
  std::strftime(buf, sizeof buf, "%Y%m%dT%H%M%SZ", &tm);
  return buf;
}

}  // namespace

namespace {

bool isSpaceError(int err) {
  return err == ENOSPC || err == EDQUOT;
}

// What a file takes on disk, roughly: whole 4 KiB blocks.
std::uint64_t onDisk(std::uint64_t bytes) {
  return (bytes + 4095) / 4096 * 4096;
}

std::string mib(std::uint64_t bytes) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.1f MiB", static_cast<double>(bytes) / (1024.0 * 1024.0));
  return buf;
}

// A file of the set being written, remembered so that a failure can remove it.
struct PlacedFile {
  int dirFd = -1;
  char name[48] = {};
};

}  // namespace

// Everything the writer keeps open and preallocated between sets.
struct SessionWriter::Impl {
  StorageOptions options;
  // The kinds of frame file a set has (its aligned frames; its raw frames with
  // storage.raw; masks next), each in <dir>/cam<i>/ under the session. Created
  // and synced in this order, placed in the reverse one: a set whose aligned
  // files are all in place has its other files too.
  struct FileKind {
    const char* dir = "";   // "" (the session's own) or a directory of its own
    const char* what = "";  // how an error names its frames
    bool enabled = false;
    ImageFormat format = ImageFormat::kPgm;
    const char* ext = "pgm";
    int dirFd = -1;  // its own directory, -1 for the session's
    std::array<int, kMaxCameras> camFd{};
  };
  static constexpr std::size_t kAligned = 0;
  static constexpr std::size_t kRaw = 1;
  std::array<FileKind, 2> kinds;
  int dirFd = -1;
  int previewFd = -1;
  int indexFd = -1;
  off_t indexSize = 0;     // bytes of complete rows: a failed append is cut back to it
  bool indexTorn = false;  // a cut-back failed: retry it before the next append
  bool previewWritten = false;
  std::array<PlacedFile, 2 * kMaxCameras> placed{};  // aligned and raw files
  int placedCount = 0;
  std::uint64_t setBytes = 0;  // bytes of the set being written

  // Free space: measured at most every freeCheckIntervalMs, estimated between.
  std::int64_t lastFreeCheckNs = 0;
  bool freeChecked = false;
  std::uint64_t freeAtCheck = 0;
  std::uint64_t writtenSinceCheck = 0;  // on-disk estimate since the last check
  std::uint64_t largestSetBytes = 0;
  std::uint64_t notStoredWhileFull = 0;  // for the resume log line

  std::int64_t lastCommitNs = 0;  // kIndex: the last syncfs()

  std::vector<std::uint8_t> staging;  // 16-bit PGM byte swap, strides
  TiffEncoder tiff;
  TiffMetadata tiffMetadata;  // the aligned TIFF files' EXIF/GPS/XMP
  PngEncoder png;             // frames
  PngEncoder previewPng;      // previews
  std::vector<char> row;

  Status openDirectories(const std::filesystem::path& dir);

  Impl() {
    kinds[kRaw].dir = "raw";
    kinds[kRaw].what = "raw frame of ";
    for (FileKind& k : kinds) k.camFd.fill(-1);
  }
  ~Impl() {
    for (const FileKind& k : kinds) {
      for (int fd : k.camFd) {
        if (fd >= 0) ::close(fd);
      }
      if (k.dirFd >= 0) ::close(k.dirFd);
    }
    if (previewFd >= 0) ::close(previewFd);
    if (indexFd >= 0) ::close(indexFd);
    if (dirFd >= 0) ::close(dirFd);
  }

  // kIndex: commits what is written when storing stops, so that rows appended
  // before a storage_full do not wait for the next append to become durable.
  void commitOnStop(std::uint64_t& syncs) {
    if (options.fsync != FsyncPolicy::kIndex) return;
    ++syncs;
    (void)::syncfs(dirFd);  // best effort: the next commit or close() reports errors
    lastCommitNs = monotonicNs();
  }

  std::uint64_t freeEstimate() const {
    return freeAtCheck > writtenSinceCheck ? freeAtCheck - writtenSinceCheck : 0;
  }

  // Removes what the set being written put under final names.
  void rollback() {
    for (int k = placedCount - 1; k >= 0; --k) {
      ::unlinkat(placed[static_cast<std::size_t>(k)].dirFd,
                 placed[static_cast<std::size_t>(k)].name, 0);
    }
    placedCount = 0;
  }

  // Writes the buffers to dirFd/tmpName and renames it to dirFd/finalName; on
  // failure the temporary is removed and the errno returned. `remember` puts the
  // file on the list rollback() removes.
  int placeFile(int fd0, const char* finalName, const char* tmpName, const void* const* parts,
                const std::size_t* sizes, int nParts, bool remember, std::uint64_t& syncs) {
    const int fd = ::openat(fd0, tmpName, O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
    if (fd < 0) return errno;
    int err = 0;
    std::uint64_t bytes = 0;
    for (int k = 0; k < nParts && err == 0; ++k) {
      err = writeAll(fd, parts[k], sizes[k]);
      bytes += sizes[k];
    }
    if (err == 0 && options.fsync == FsyncPolicy::kEveryFrame) {
      ++syncs;
      if (::fdatasync(fd) != 0) err = errno;
    }
    if (::close(fd) != 0 && err == 0) err = errno;
    if (err == 0 && ::renameat(fd0, tmpName, fd0, finalName) != 0) err = errno;
    if (err != 0) {
      ::unlinkat(fd0, tmpName, 0);
      return err;
    }
    if (remember) {
      PlacedFile& p = placed[static_cast<std::size_t>(placedCount++)];
      p.dirFd = fd0;
      std::snprintf(p.name, sizeof p.name, "%s", finalName);
    }
    setBytes += bytes;
    writtenSinceCheck += onDisk(bytes);
    return 0;
  }

  // Encodes `img` (8/16-bit mono) in `format` into the preallocated buffers and
  // places it as dirFd0/finalName (remembered for rollback). 0 or the errno;
  // *encodeFailed tells an encoder failure (EIO) from an I/O one.
  int writeImage(const cv::Mat& img, ImageFormat format, int dirFd0, const char* finalName,
                 const TiffExtras* tiffExtras, bool* encodeFailed, std::uint64_t& syncs) {
    *encodeFailed = false;
    char tmpName[256];  // sized so GCC can prove no truncation
    std::snprintf(tmpName, sizeof tmpName, ".%s.tmp", finalName);
    const void* parts[2] = {};
    std::size_t sizes[2] = {};
    int nParts = 0;
    char pgmHeader[48];
    const bool wide = img.depth() == CV_16U;
    const std::size_t dataBytes = img.total() * img.elemSize();
    switch (format) {
      case ImageFormat::kPgm: {
        const int h = std::snprintf(pgmHeader, sizeof pgmHeader, "P5\n%d %d\n%d\n", img.cols,
                                    img.rows, wide ? 65535 : 255);
        parts[0] = pgmHeader;
        sizes[0] = static_cast<std::size_t>(h);
        if (!wide && img.isContinuous()) {
          parts[1] = img.data;  // straight from the frame memory
        } else {
          // PGM stores 16-bit samples big-endian (most significant byte first).
          if (staging.size() < dataBytes) staging.resize(dataBytes);
          std::uint8_t* out = staging.data();
          const std::size_t rowBytes = static_cast<std::size_t>(img.cols) * img.elemSize();
          for (int y = 0; y < img.rows; ++y, out += rowBytes) {
            if (wide) {
              const auto* src = img.ptr<std::uint16_t>(y);
              for (int x = 0; x < img.cols; ++x) {
                out[2 * x] = static_cast<std::uint8_t>(src[x] >> 8);
                out[2 * x + 1] = static_cast<std::uint8_t>(src[x] & 0xFF);
              }
            } else {
              std::memcpy(out, img.ptr(y), rowBytes);
            }
          }
          parts[1] = staging.data();
        }
        sizes[1] = dataBytes;
        nParts = 2;
        break;
      }
      case ImageFormat::kTiff: {
        const std::size_t n = tiff.encode(img, options.tiffCodec, options.tiffLevel, tiffExtras);
        if (n == 0) {
          *encodeFailed = true;
          return EIO;
        }
        parts[0] = tiff.data();
        sizes[0] = n;
        nParts = 1;
        break;
      }
      case ImageFormat::kPng: {
        if (!png.encode(img, options.pngLevel)) {
          *encodeFailed = true;
          return EIO;
        }
        parts[0] = png.data();
        sizes[0] = png.size();
        nParts = 1;
        break;
      }
    }
    return placeFile(dirFd0, finalName, tmpName, parts, sizes, nParts, true, syncs);
  }
};

namespace {

// The options a session can be opened with; the error names the field.
Status validateOptions(const StorageOptions& options) {
  if (options.cameras < 1 || options.cameras > kMaxCameras) {
    return Status::error("storage: cameras must be 1.." + std::to_string(kMaxCameras) + ", not " +
                         std::to_string(options.cameras));
  }
  if (options.pngLevel < 0 || options.pngLevel > 9) {
    return Status::error("storage: png_level must be 0..9, not " +
                         std::to_string(options.pngLevel));
  }
  const bool anyTiff = options.format == ImageFormat::kTiff ||
                       (options.rawEnabled && options.rawFormat == ImageFormat::kTiff);
  if (anyTiff && options.tiffCodec != TiffCodec::kNone) {
    const int maxLevel = options.tiffCodec == TiffCodec::kDeflate ? 9 : 19;
    if (options.tiffLevel < 1 || options.tiffLevel > maxLevel) {
      return Status::error("storage: tiff_level must be 1.." + std::to_string(maxLevel) + " for " +
                           toString(options.tiffCodec) + ", not " +
                           std::to_string(options.tiffLevel));
    }
  }
  if (options.previewEvery < 0) {
    return Status::error("storage: preview_every must be >= 0, not " +
                         std::to_string(options.previewEvery));
  }
  if (options.previewEvery > 0 && options.cameras < 2) {
    return Status::error("storage: preview_every needs at least 2 cameras (it overlays two)");
  }
  if (options.freeCheckIntervalMs < 0) {
    return Status::error("storage: free_check_ms must be >= 0, not " +
                         std::to_string(options.freeCheckIntervalMs));
  }
  if (options.fsyncIntervalMs < 0) {
    return Status::error("storage: fsync_interval_ms must be >= 0, not " +
                         std::to_string(options.fsyncIntervalMs));
  }
  if (options.root.empty()) return Status::error("storage: no root directory given");
  return Status::ok();
}

// A new directory per session: mkdir() fails with EEXIST rather than reuse one.
Result<fs::path> makeSessionDirectory(const StorageOptions& options) {
  std::error_code ec;
  fs::create_directories(options.root, ec);
  if (ec) {
    return Status::error("storage root '" + options.root.string() +
                         "': cannot create: " + errnoText(ec.value()));
  }

  const std::string stamp = utcStamp();
  fs::path dir;
  for (int n = 1;; ++n) {
    dir = options.root / (n == 1 ? stamp : stamp + "-" + std::to_string(n));
    if (::mkdir(dir.c_str(), 0755) == 0) break;
    const int err = errno;
    if (err != EEXIST || n >= 10000) {
      return Status::error("storage: cannot create the session directory '" + dir.string() +
                           "': " + errnoText(err));
    }
  }
  return dir;
}

}  // namespace

// The session directory, a directory per camera (and per raw camera), the
// previews' directory, each kept open.
Status SessionWriter::Impl::openDirectories(const fs::path& dir) {
  const StorageOptions& o = options;
  auto fail = [&](const fs::path& p, int err) {
    return Status::error("storage: cannot create '" + p.string() + "': " + errnoText(err));
  };
  dirFd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (dirFd < 0) {
    const int err = errno;
    return fail(dir, err);
  }
  auto makeSubdir = [&](const std::string& name, int& fd) -> int {
    if (::mkdirat(dirFd, name.c_str(), 0755) != 0) return errno;
    fd = ::openat(dirFd, name.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
    return fd < 0 ? errno : 0;
  };
  for (FileKind& k : kinds) {
    if (!k.enabled) continue;
    const std::string prefix = *k.dir != '\0' ? std::string(k.dir) + "/" : "";
    if (*k.dir != '\0') {
      if (int err = makeSubdir(k.dir, k.dirFd); err != 0) return fail(dir / k.dir, err);
    }
    for (int i = 0; i < o.cameras; ++i) {
      const std::string name = prefix + "cam" + std::to_string(i);
      if (int err = makeSubdir(name, k.camFd[static_cast<std::size_t>(i)]); err != 0) {
        return fail(dir / name, err);
      }
    }
  }
  if (o.previewEvery > 0) {
    if (int err = makeSubdir("previews", previewFd); err != 0) {
      return fail(dir / "previews", err);
    }
  }
  return Status::ok();
}

Result<std::unique_ptr<SessionWriter>> SessionWriter::open(const StorageOptions& options) {
  if (Status s = validateOptions(options); !s) return s;
  auto dir = makeSessionDirectory(options);
  if (!dir) return dir.status();

  std::unique_ptr<SessionWriter> w(new SessionWriter());
  w->impl_ = std::make_unique<Impl>();
  w->dir_ = dir.value();
  Impl& im = *w->impl_;
  im.options = options;
  im.kinds[Impl::kAligned].enabled = true;
  im.kinds[Impl::kAligned].format = options.format;
  im.kinds[Impl::kRaw].enabled = options.rawEnabled;
  im.kinds[Impl::kRaw].format = options.rawFormat;
  for (Impl::FileKind& k : im.kinds) k.ext = extensionOf(k.format);
  if (Status s = im.openDirectories(w->dir_); !s) return s;

  const IndexLayout layout{options.cameras, options.ssimScale, options.rawEnabled,
                           options.poseColumns};
  const std::string header = indexHeader(layout);
  im.indexFd =
      ::openat(im.dirFd, "index.csv", O_WRONLY | O_CREAT | O_EXCL | O_APPEND | O_CLOEXEC, 0644);
  if (im.indexFd < 0) {
    const int err = errno;
    return Status::error("storage: cannot create '" + (w->dir_ / "index.csv").string() +
                         "': " + errnoText(err));
  }
  if (int err = writeAll(im.indexFd, header.data(), header.size()); err != 0) {
    return Status::error("storage: cannot write '" + (w->dir_ / "index.csv").string() +
                         "': " + errnoText(err));
  }
  im.indexSize = static_cast<off_t>(header.size());

  // The session itself survives a power cut: its entry in the root, its
  // subdirectories and the index header.
  if (options.fsync != FsyncPolicy::kNone) {
    int err = 0;
    if (::fdatasync(im.indexFd) != 0 || ::fsync(im.dirFd) != 0) err = errno;
    for (const Impl::FileKind& k : im.kinds) {
      if (err == 0 && k.dirFd >= 0 && ::fsync(k.dirFd) != 0) err = errno;
    }
    const int rootFd = ::open(options.root.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
    if (err == 0 && (rootFd < 0 || ::fsync(rootFd) != 0)) err = errno;
    if (rootFd >= 0) ::close(rootFd);
    w->counters_.syncs += 3;
    if (err != 0) {
      return Status::error("storage: cannot sync the new session '" + w->dir_.string() +
                           "': " + errnoText(err));
    }
  }

  im.row.resize(indexRowBound(layout));  // room for the longest row
  const std::int64_t now = monotonicNs();
  im.lastCommitNs = now;
  w->refreshFreeSpace(now, true);
  if (options.minFreeBytes > 0 && im.freeAtCheck < options.minFreeBytes) {
    w->state_ = StorageState::kFull;
    ++w->counters_.fullEvents;
    w->lastError_ = "storage: " + mib(im.freeAtCheck) + " free on '" + options.root.string() +
                    "', below storage.min_free_mb (" + mib(options.minFreeBytes) + ")";
    spdlog::warn("{}: not storing sets until space is freed", w->lastError_);
  }
  return w;
}

SessionWriter::~SessionWriter() {
  (void)close();
}

Status SessionWriter::close() {
  if (!impl_ || state_ == StorageState::kClosed) return Status::ok();
  Impl& im = *impl_;
  state_ = StorageState::kClosed;
  Status result = Status::ok();
  const std::string index = (dir_ / "index.csv").string();
  auto failed = [&](const std::string& what, int err) {
    if (result.isOk()) result = Status::error("storage: " + what + ": " + errnoText(err));
  };
  if (im.indexTorn && ::ftruncate(im.indexFd, im.indexSize) != 0) {
    const int err = errno;
    failed("cannot cut the torn row off '" + index + "'", err);
  }
  // Durable on close under every policy: files, directory entries, index.
  ++counters_.syncs;
  if (::syncfs(im.dirFd) != 0) {
    const int err = errno;
    failed("cannot flush '" + dir_.string() + "'", err);
  }
  if (::close(im.indexFd) != 0) {
    const int err = errno;
    failed("cannot close '" + index + "'", err);
  }
  im.indexFd = -1;
  if (!result) lastError_ = result.message();
  return result;
}

bool SessionWriter::refreshFreeSpace(std::int64_t nowNs, bool force) {
  Impl& im = *impl_;
  if (!force && im.freeChecked &&
      nowNs - im.lastFreeCheckNs < im.options.freeCheckIntervalMs * 1'000'000) {
    return false;
  }
  im.freeChecked = true;
  im.lastFreeCheckNs = nowNs;
  ++counters_.freeSpaceChecks;
  struct statvfs st {};
  if (::fstatvfs(im.dirFd, &st) != 0) return false;  // keep the estimate
  // f_bavail: what an unprivileged writer may use; the blocks reserved for root
  // stay for the rest of the system.
  im.freeAtCheck = static_cast<std::uint64_t>(st.f_bavail) * st.f_frsize;
  im.writtenSinceCheck = 0;
  counters_.freeBytes = im.freeAtCheck;
  return true;
}

Status SessionWriter::fail(const FrameSet& set, int err, std::string what) {
  Impl& im = *impl_;
  im.rollback();
  ++counters_.writeErrors;
  ++counters_.setsNotStored;
  lastError_ = "storage: set " + std::to_string(set.seq) + ": " + what + ": " + errnoText(err);
  if (isSpaceError(err)) {
    // Known full: no statvfs() needed to say so, the next due check measures.
    im.freeAtCheck = 0;
    im.writtenSinceCheck = 0;
    counters_.freeBytes = 0;
    if (state_ != StorageState::kFull) {
      state_ = StorageState::kFull;
      im.commitOnStop(counters_.syncs);
      ++counters_.fullEvents;
      im.notStoredWhileFull = 1;
      spdlog::warn("{}; storage_full: not storing sets until space is freed", lastError_);
    }
  } else if (state_ == StorageState::kWriting) {
    // (kFull stays kFull: only a free-space check ends it.)
    spdlog::error("{}", lastError_);
    state_ = StorageState::kError;
  }
  return Status::error(lastError_);
}

Status SessionWriter::write(const FrameSet& set, std::optional<double> ssim, bool lowQuality,
                            const FrameSet* raw) {
  SetItem item;
  item.aligned = set;
  if (raw != nullptr) item.raw = *raw;
  item.record.disparityPx = set.disparityPx;
  item.record.mapsDisparityPx =
      set.disparityPx;  // a bare frame set: the whole disparity in its maps
  item.record.disparitySource = set.disparitySource;
  item.record.alignNs = set.alignNs;
  if (ssim.has_value()) item.record.ssim = *ssim;
  item.record.lowQuality = lowQuality;
  return write(item);
}

Status SessionWriter::write(const SetItem& item) {
  const FrameSet& set = item.aligned;
  Impl& im = *impl_;
  const StorageOptions& opt = im.options;
  if (state_ == StorageState::kClosed) {
    ++counters_.setsNotStored;
    return Status::error("storage: write() after close() of '" + dir_.string() + "'");
  }
  std::uint64_t pixelBytes = 0;
  if (Status s = checkSet(item, &pixelBytes); !s) return s;
  const std::int64_t now = monotonicNs();
  if (Status s = admit(set, pixelBytes, now); !s) return s;

  const auto seq = static_cast<unsigned long long>(set.seq);
  im.placedCount = 0;
  im.setBytes = 0;
  SetFileNames names;
  for (int i = 0; i < opt.cameras; ++i) {
    for (std::size_t k = 0; k < im.kinds.size(); ++k) {
      std::snprintf(names.byKind[k][i], sizeof names.byKind[k][i], "%06llu.%s", seq,
                    im.kinds[k].ext);
    }
  }
  if (Status s = placeFiles(item, names); !s) return s;
  if (Status s = syncDirectories(set); !s) return s;
  if (Status s = appendRow(item, names); !s) return s;
  im.placedCount = 0;  // the set is stored: nothing to roll back from here on

  ++counters_.setsWritten;
  for (const Impl::FileKind& k : im.kinds) {
    if (k.enabled) counters_.filesWritten += static_cast<std::uint64_t>(opt.cameras);
  }
  if (state_ == StorageState::kError) state_ = StorageState::kWriting;
  commitRow(set, now);
  writePreview(set);
  counters_.bytesWritten += im.setBytes;
  im.largestSetBytes = std::max(im.largestSetBytes, onDisk(im.setBytes));
  return Status::ok();
}

// The set is one the session can store: its cameras, its raw frames, its images.
Status SessionWriter::checkSet(const SetItem& item, std::uint64_t* pixelBytes) {
  const FrameSet& set = item.aligned;
  const FrameSet* raw = item.raw.cameras > 0 ? &item.raw : nullptr;
  Impl& im = *impl_;
  const StorageOptions& opt = im.options;
  if (set.cameras != opt.cameras) {
    return fail(
        set, EINVAL,
        std::to_string(set.cameras) + " cameras, the session has " + std::to_string(opt.cameras));
  }
  if (opt.rawEnabled && (raw == nullptr || raw->cameras != opt.cameras)) {
    return fail(set, EINVAL, "storage.raw is enabled but the set comes without its raw frames");
  }
  for (std::size_t k = 0; k < im.kinds.size(); ++k) {
    if (!im.kinds[k].enabled) continue;
    const FrameSet& frames = k == Impl::kAligned ? set : *raw;
    for (int i = 0; i < opt.cameras; ++i) {
      const Frame* f = frames.frames[static_cast<std::size_t>(i)];
      if (f == nullptr || f->image.empty() ||
          (f->image.type() != CV_8UC1 && f->image.type() != CV_16UC1)) {
        return fail(set, EINVAL,
                    std::string(im.kinds[k].what) + "camera " + std::to_string(i) +
                        ": no image, or not 8-bit or 16-bit mono");
      }
      *pixelBytes += onDisk(f->image.total() * f->image.elemSize());
    }
  }
  return Status::ok();
}

// Space: measured at most every freeCheckIntervalMs, estimated in between. An
// error: the set is not stored (kFull).
Status SessionWriter::admit(const FrameSet& set, std::uint64_t pixelBytes, std::int64_t now) {
  Impl& im = *impl_;
  const StorageOptions& opt = im.options;
  const std::uint64_t setEstimate = std::max(im.largestSetBytes, pixelBytes);
  refreshFreeSpace(now, false);
  if (state_ == StorageState::kFull) {
    if (im.freeEstimate() < opt.minFreeBytes + 2 * setEstimate) {
      ++counters_.setsNotStored;
      ++im.notStoredWhileFull;
      return Status::error("storage full: set " + std::to_string(set.seq) + " not stored (" +
                           lastError_ + ")");
    }
    spdlog::info("storage: {} free on '{}' again, writing resumes ({} sets not stored)",
                 mib(im.freeEstimate()), opt.root.string(), im.notStoredWhileFull);
    state_ = StorageState::kWriting;
  } else if (opt.minFreeBytes > 0 && im.freeEstimate() < opt.minFreeBytes + setEstimate) {
    state_ = StorageState::kFull;
    im.commitOnStop(counters_.syncs);
    ++counters_.fullEvents;
    ++counters_.setsNotStored;
    im.notStoredWhileFull = 1;
    lastError_ = "storage: " + mib(im.freeEstimate()) + " free on '" + opt.root.string() +
                 "', a set would take it below storage.min_free_mb (" + mib(opt.minFreeBytes) + ")";
    spdlog::warn("{}; storage_full: not storing sets until space is freed", lastError_);
    return Status::error("storage full: set " + std::to_string(set.seq) + " not stored (" +
                         lastError_ + ")");
  }
  return Status::ok();
}

Status SessionWriter::placeFiles(const SetItem& item, const SetFileNames& names) {
  const FrameSet& set = item.aligned;
  const FrameSet* raw = item.raw.cameras > 0 ? &item.raw : nullptr;
  Impl& im = *impl_;
  const StorageOptions& opt = im.options;
  const std::int64_t captureUtcNs =
      item.record.captureUtcNs != 0 ? item.record.captureUtcNs : setCaptureUtcNs(set);
  // The other kinds first, the aligned frames last (Impl::kinds).
  for (std::size_t k = im.kinds.size(); k-- > 0;) {
    const Impl::FileKind& kind = im.kinds[k];
    if (!kind.enabled) continue;
    const FrameSet& frames = k == Impl::kAligned ? set : *raw;
    for (int i = 0; i < opt.cameras; ++i) {
      const char* name = names.byKind[k][i];
      auto where = [&] {
        return "'" +
               (dir_ / kind.dir / ("cam" + std::to_string(i)) / name).lexically_normal().string() +
               "'";
      };
      bool encodeFailed = false;
      const int fd = kind.camFd[static_cast<std::size_t>(i)];
      const TiffExtras* extras = nullptr;
      if (k == Impl::kAligned && kind.format == ImageFormat::kTiff) {
        extras = im.tiffMetadata.build(opt.frameTags[static_cast<std::size_t>(i)], captureUtcNs,
                                       item.record.pose);
        if (extras == nullptr) {
          return fail(set, EINVAL, "metadata of " + where() + ": " + im.tiffMetadata.error());
        }
      }
      if (int err = im.writeImage(frames.frames[static_cast<std::size_t>(i)]->image, kind.format,
                                  fd, name, extras, &encodeFailed, counters_.syncs);
          err != 0) {
        if (encodeFailed) {
          return fail(set, err,
                      kind.format == ImageFormat::kPng
                          ? "cannot encode PNG " + where() + " (" + im.png.error() + ")"
                          : "cannot encode TIFF " + where() + " (" + im.tiff.error() + ")");
        }
        return fail(set, err, "cannot write " + where());
      }
    }
  }
  return Status::ok();
}

Status SessionWriter::syncDirectories(const FrameSet& set) {
  Impl& im = *impl_;
  const StorageOptions& opt = im.options;
  // kEveryFrame: the renames are durable before the row that names them.
  if (opt.fsync != FsyncPolicy::kEveryFrame) return Status::ok();
  for (int i = 0; i < opt.cameras; ++i) {
    for (const Impl::FileKind& kind : im.kinds) {
      if (!kind.enabled) continue;
      ++counters_.syncs;
      if (::fsync(kind.camFd[static_cast<std::size_t>(i)]) != 0) {
        const int err = errno;
        return fail(
            set, err,
            "cannot sync '" + (dir_ / kind.dir / ("cam" + std::to_string(i))).string() + "'");
      }
    }
  }
  return Status::ok();
}

// The index row, formatted from the set's record into the preallocated
// buffer; its length, 0 when it does not fit.
std::size_t SessionWriter::formatRow(const SetItem& item, const SetFileNames& names) {
  Impl& im = *impl_;
  const StorageOptions& opt = im.options;
  const IndexLayout layout{opt.cameras, opt.ssimScale, opt.rawEnabled, opt.poseColumns};
  return formatIndexRow(layout, item.aligned, item.record, names.byKind[Impl::kAligned],
                        names.byKind[Impl::kRaw], im.row.data(), im.row.size());
}

// Appends the row in one write; a partial append is cut back.
Status SessionWriter::appendRow(const SetItem& item, const SetFileNames& names) {
  const FrameSet& set = item.aligned;
  Impl& im = *impl_;
  const std::size_t rowBytes = formatRow(item, names);
  if (rowBytes == 0) return fail(set, EOVERFLOW, "index row too long");
  auto indexPath = [&] { return "'" + (dir_ / "index.csv").string() + "'"; };
  if (im.indexTorn) {
    if (::ftruncate(im.indexFd, im.indexSize) != 0) {
      const int err = errno;
      return fail(set, err, "cannot cut the torn row off " + indexPath());
    }
    im.indexTorn = false;
  }
  const ssize_t n = ::write(im.indexFd, im.row.data(), rowBytes);
  if (n != static_cast<ssize_t>(rowBytes)) {
    const int err = n < 0 ? errno : ENOSPC;  // a short append: the device is full
    // Cut a partial row off so that the next row does not start mid-line.
    if (n > 0 && ::ftruncate(im.indexFd, im.indexSize) != 0) im.indexTorn = true;
    return fail(set, err, "cannot append to " + indexPath());
  }
  im.indexSize += static_cast<off_t>(rowBytes);
  im.setBytes += rowBytes;
  im.writtenSinceCheck += rowBytes;
  return Status::ok();
}

// Durability of the row (the set stays stored if this fails: its files and row
// are in place, only the flush failed).
void SessionWriter::commitRow(const FrameSet& set, std::int64_t now) {
  Impl& im = *impl_;
  const StorageOptions& opt = im.options;
  int syncErr = 0;
  if (opt.fsync == FsyncPolicy::kEveryFrame) {
    ++counters_.syncs;
    if (::fdatasync(im.indexFd) != 0) syncErr = errno;
  } else if (opt.fsync == FsyncPolicy::kIndex &&
             now - im.lastCommitNs >= opt.fsyncIntervalMs * 1'000'000) {
    ++counters_.syncs;
    im.lastCommitNs = now;
    if (::syncfs(im.dirFd) != 0) syncErr = errno;
  }
  if (syncErr != 0) {
    ++counters_.writeErrors;
    lastError_ = "storage: set " + std::to_string(set.seq) + ": cannot flush '" + dir_.string() +
                 "': " + errnoText(syncErr);
    spdlog::error("{}", lastError_);
  }
}

// The preview is not named by the index: a failed one costs only itself.
void SessionWriter::writePreview(const FrameSet& set) {
  Impl& im = *impl_;
  const StorageOptions& opt = im.options;
  const auto seq = static_cast<unsigned long long>(set.seq);
  if (opt.previewEvery > 0 &&
      (!im.previewWritten || set.seq % static_cast<std::uint64_t>(opt.previewEvery) == 0)) {
    cv::Mat ref = set.frames[0]->image;
    cv::Mat other = set.frames[1]->image;
    if (!opt.previewCrop.empty()) {
      const cv::Rect crop = opt.previewCrop & cv::Rect(0, 0, ref.cols, ref.rows) &
                            cv::Rect(0, 0, other.cols, other.rows);
      if (!crop.empty()) {
        ref = ref(crop);
        other = other(crop);
      }
    }
    const cv::Mat overlay = makeOverlay(ref, other);
    char finalName[40];
    char tmpName[48];
    std::snprintf(finalName, sizeof finalName, "overlay_%06llu.png", seq);
    std::snprintf(tmpName, sizeof tmpName, ".%s.tmp", finalName);
    int err = 0;
    if (overlay.empty() || !im.previewPng.encode(overlay, 1)) {
      err = EINVAL;
    } else {
      const void* parts[1] = {im.previewPng.data()};
      const std::size_t sizes[1] = {im.previewPng.size()};
      err = im.placeFile(im.previewFd, finalName, tmpName, parts, sizes, 1, false, counters_.syncs);
    }
    if (err == 0) {
      im.previewWritten = true;
      ++counters_.previewsWritten;
    } else {
      ++counters_.writeErrors;
      lastError_ = "storage: cannot write the preview '" +
                   (dir_ / "previews" / finalName).string() + "': " +
                   (err == EINVAL && !im.previewPng.error().empty() ? im.previewPng.error()
                                                                    : errnoText(err));
      if (isSpaceError(err)) {
        // The set is stored; the next one would not fit either.
        im.freeAtCheck = 0;
        im.writtenSinceCheck = 0;
        state_ = StorageState::kFull;
        im.commitOnStop(counters_.syncs);
        ++counters_.fullEvents;
        im.notStoredWhileFull = 0;
        spdlog::warn("{}; storage_full: not storing sets until space is freed", lastError_);
      }
    }
  }
}

cv::Mat makeOverlay(const cv::Mat& reference, const cv::Mat& other) {
  if (reference.empty() || other.empty() || reference.size() != other.size()) return {};
  auto toMono = [](const cv::Mat& m) {
    if (m.channels() == 1) return m;
    cv::Mat g;
    cv::cvtColor(m, g, m.channels() == 4 ? cv::COLOR_BGRA2GRAY : cv::COLOR_BGR2GRAY);
    return g;
  };
  const cv::Mat a = toMono(reference);
  const cv::Mat b = toMono(other);
  cv::Mat a8, b8;
  if (a.depth() == CV_8U && b.depth() == CV_8U) {
    a8 = a;
    b8 = b;
  } else {
    // One scale for both, from their common maximum: 10- or 12-bit data in 16-bit
    // words stays visible, and the two colours stay comparable.
    double maxA = 0, maxB = 0;
    cv::minMaxLoc(a, nullptr, &maxA);
    cv::minMaxLoc(b, nullptr, &maxB);
    auto scaleOf = [](const cv::Mat& m, double commonMax) {
      if (m.depth() == CV_8U) return 1.0;
      return commonMax > 0 ? 255.0 / commonMax : 0.0;
    };
    const double common =
        std::max(a.depth() == CV_8U ? 0.0 : maxA, b.depth() == CV_8U ? 0.0 : maxB);
    a.convertTo(a8, CV_8U, scaleOf(a, common));
    b.convertTo(b8, CV_8U, scaleOf(b, common));
  }
  cv::Mat out;
  const cv::Mat planes[3] = {b8, a8, b8};  // B, G, R: reference green, other magenta
  cv::merge(planes, 3, out);
  return out;
}

}  // namespace alignd
