#pragma once

#include <array>
#include <cstdint>
#include <filesystem>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "daemon/core/frame_set.h"
#include "daemon/core/set_item.h"
#include "daemon/core/status.h"
#include "daemon/storage/frame_metadata.h"
#include "daemon/storage/index_columns.h"
#include "daemon/storage/set_writer.h"
#include "daemon/storage/tiff_encoder.h"

namespace alignd {

enum class ImageFormat : std::uint8_t { kPgm, kTiff, kPng };
const char* toString(ImageFormat format);
Result<ImageFormat> parseImageFormat(const std::string& text);  // "pgm" | "tiff" | "png"

// When the writer asks the kernel to put data on the device. What a crash or a
// power cut can cost under each policy:
//
//   kNone        no fsync/fdatasync/syncfs while recording; close() syncs the
//                session once. A killed process loses nothing it completed (the
//                page cache survives it). A power cut loses what the kernel had
//                not written back yet (Linux default: up to ~30 s), and rows of
//                the index may then name files that are missing or incomplete.
//   kIndex       (default) periodic commits: after an index append, at most once
//                per fsyncIntervalMs (and when storing stops for storage_full, and
//                in close()), one syncfs() of the output filesystem puts the frame
//                files, their directory entries and the index on the device
//                together. A power cut loses at most the sets appended since the
//                last commit (fsyncIntervalMs plus the commit in flight), and rows
//                among those may name missing or incomplete files; every row up to
//                the last commit names complete files. syncfs() flushes the whole
//                filesystem: put the output on a filesystem of its own.
//   kEveryFrame  per set: fdatasync() of each file before its rename, fsync() of
//                each camera directory after the renames, then the index row is
//                appended and fdatasync()ed. A power cut loses at most the set being
//                written; every row that survives names complete files. Costs
//                2 x cameras + 1 flushes per set.
//
// Every policy except kNone also fsyncs the output root and the new session
// directory when a session is opened, so the session itself survives.
enum class FsyncPolicy : std::uint8_t { kNone, kIndex, kEveryFrame };
const char* toString(FsyncPolicy policy);
Result<FsyncPolicy> parseFsyncPolicy(const std::string& text);  // "none" | "index" | "every_frame"

struct StorageOptions {
  std::filesystem::path root;  // the output root; one directory per session under it
  int cameras = 2;
  ImageFormat format = ImageFormat::kPgm;
  int pngLevel = 1;                        // 0..9, for kPng
  TiffCodec tiffCodec = TiffCodec::kNone;  // for kTiff
  // For a compressed TIFF: deflate 1..9, zstd 1..19 (1 = fastest).
  int tiffLevel = 1;
  // Write a false-colour overlay (reference green, camera 1 magenta) of every
  // Nth set as previews/overlay_<seq>.png; 0 = none. The first set always gets
  // one when > 0.
  int previewEvery = 0;
  // Crop of the preview (the valid overlap); empty = whole image.
  cv::Rect previewCrop;
  // Free space to leave on the output filesystem: the writer stops storing sets
  // (state kFull) before a set would take the free space below this, and resumes
  // when free space is back above it plus two sets. 0 = write until the
  // filesystem itself reports ENOSPC/EDQUOT.
  std::uint64_t minFreeBytes = 300ull << 20;
  // How often the writer may call statvfs(): at most once per interval, never per
  // set (between checks it subtracts what it wrote). 0 = before every set.
  std::int64_t freeCheckIntervalMs = 1000;
  FsyncPolicy fsync = FsyncPolicy::kIndex;
  // kIndex: the longest time between two commits.
  std::int64_t fsyncIntervalMs = 1000;
  // > 0: the index also gets the columns ssim_scale (this value: SSIM measured
  // at 1/ssimScale of full resolution) and quality_flag ("low" for a set whose
  // score fell below the quality threshold; it is stored all the same).
  int ssimScale = 0;
  // storage.raw: each camera's frame as captured (before alignment) is stored
  // beside the aligned one as raw/cam<i>/<seq>.<ext> in rawFormat (the same
  // compression options), with the same temporary-name + rename and fsync
  // policy, before the index row; the index then gets the columns
  // disparity_exact (the disparity of the maps, the shortest text that reads back
  // to the identical double) and raw_cam<i>. What `alignd replay --session`
  // re-aligns from.
  bool rawEnabled = false;
  ImageFormat rawFormat = ImageFormat::kPgm;
  // format kTiff: what each camera's aligned frame files say about their source
  // (EXIF, XMP), besides the capture time and the set's pose (GPS, attitude)
  // from its record. Raw frames carry no metadata.
  std::array<FrameTags, kMaxCameras> frameTags{};
  // The index gets the pose columns lat_deg, lon_deg, alt_msl_m, alt_agl_m,
  // roll_deg, pitch_deg, yaw_deg, telemetry_age_ms after all others, from each
  // set's record (empty where unknown): set when telemetry is configured.
  bool poseColumns = false;
};

// The writer's state machine: open() -> kWriting; a set that fails for lack of
// space (ENOSPC, EDQUOT, or the minFreeBytes guard) -> kFull, in which sets are
// counted as not stored without touching the disk until a free-space check finds
// room again -> kWriting. A set that fails for another reason (EIO, EROFS, ...)
// -> kError until the next set is stored. close() -> kClosed (write() rejected).
enum class StorageState : std::uint8_t { kWriting, kFull, kError, kClosed };
const char* toString(StorageState state);  // "writing" | "storage_full" | "error" | "closed"

struct StorageCounters {
  std::uint64_t setsWritten = 0;
  std::uint64_t setsNotStored = 0;  // sets given to write() and not stored, any reason
  std::uint64_t filesWritten = 0;   // frame files, aligned and raw (previews not included)
  std::uint64_t bytesWritten = 0;   // frame files, previews and index rows
  std::uint64_t writeErrors = 0;    // failed operations (a set or a preview lost to each)
  std::uint64_t fullEvents = 0;     // transitions into kFull
  std::uint64_t previewsWritten = 0;
  std::uint64_t freeSpaceChecks = 0;  // statvfs() calls
  std::uint64_t syncs = 0;            // fsync/fdatasync/syncfs calls
  std::uint64_t freeBytes = 0;        // available to the writer at the last check
};

// Writes a recording session: a directory `<root>/<UTC time>[-n]/` holding
// cam<i>/<seq>.<ext> per camera and index.csv with one row per frame set:
//   seq,t_cam0_ns,...,disparity_px,disparity_source,align_ms,ssim,file_cam0,...
// (ssim empty when not computed; with ssimScale > 0 the columns
// ssim_scale,quality_flag follow ssim; with rawEnabled the columns
// disparity_exact,raw_cam0,... follow the file columns). A file appears under its final name only
// when complete (written to a temporary name beginning with '.' and ending in ".tmp", then
// renamed); an index row is appended only after all its files are in place, as one write() of a
// whole line (a failed append is cut back), so the index only ever names files that exist. A set
// that fails leaves none of its files under a final name. Previews are not named by the index; a
// failed preview costs the preview only.
//
// Thread safety: not thread-safe; one thread (the writer stage) calls everything.
// Ownership: write() borrows the set's frames for the duration of the call.
class SessionWriter final : public SetWriter {
 public:
  // Creates a new session directory (never reuses or touches an existing one).
  static Result<std::unique_ptr<SessionWriter>> open(const StorageOptions& options);
  ~SessionWriter() override;
  SessionWriter(const SessionWriter&) = delete;
  SessionWriter& operator=(const SessionWriter&) = delete;

  // Writes one aligned set (images from item.aligned.frames[0..cameras)), its
  // index row from item.record (the ssim column empty when record.ssim is NaN;
  // lowQuality: flagged in the index), and, with rawEnabled, the frames it was
  // aligned from (item.raw, required then). On error
  // nothing of the set stays under a final name, no row is written, the set is counted as not
  // stored, and the returned error names the path and the errno. In kFull the call touches nothing
  // on disk (except a due free-space check) and returns an error.
  Status write(const SetItem& item) override;
  // The same for a bare set (tools, tests): its record from set.disparityPx,
  // set.disparitySource, set.alignNs and the arguments.
  Status write(const FrameSet& set, std::optional<double> ssim = std::nullopt,
               bool lowQuality = false, const FrameSet* raw = nullptr);
  // Makes the session durable (syncfs) and closes the index. Also done by the
  // destructor.
  Status close();

  const std::filesystem::path& sessionDir() const { return dir_; }
  StorageState state() const { return state_; }
  StorageCounters counters() const { return counters_; }
  // The message of the last failure ("" when none yet).
  const std::string& lastError() const { return lastError_; }

 private:
  SessionWriter() = default;
  struct Impl;
  // The file names of one set, per camera ("<seq>.<ext>").
  struct SetFileNames {
    FrameFileNames byKind[2];  // per file kind (Impl::kinds)
  };
  // The steps of write(), in order.
  Status checkSet(const SetItem& item, std::uint64_t* pixelBytes);
  Status admit(const FrameSet& set, std::uint64_t pixelBytes, std::int64_t now);
  Status placeFiles(const SetItem& item, const SetFileNames& names);
  Status syncDirectories(const FrameSet& set);
  std::size_t formatRow(const SetItem& item, const SetFileNames& names);
  Status appendRow(const SetItem& item, const SetFileNames& names);
  void commitRow(const FrameSet& set, std::int64_t now);
  void writePreview(const FrameSet& set);
  Status fail(const FrameSet& set, int err, std::string what);
  bool refreshFreeSpace(std::int64_t nowNs, bool force);
  std::unique_ptr<Impl> impl_;
  std::filesystem::path dir_;
  StorageState state_ = StorageState::kWriting;
  StorageCounters counters_;
  std::string lastError_;
};

// The false-colour overlay: reference in green, other in magenta (8-bit BGR).
cv::Mat makeOverlay(const cv::Mat& reference, const cv::Mat& other);

}  // namespace alignd
