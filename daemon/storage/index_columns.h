#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "daemon/core/frame_set.h"
#include "daemon/core/set_item.h"
#include "daemon/core/status.h"

namespace alignd {

// What a session's index holds: which optional columns it has.
struct IndexLayout {
  int cameras = 2;
  int ssimScale = 0;  // > 0: the columns ssim_scale and quality_flag
  bool raw = false;   // the columns disparity_exact and raw_cam<i>
  bool pose = false;  // the pose columns lat_deg ... telemetry_age_ms (telemetry configured)
};

// The columns of index.csv, declared once (kIndexColumns): the header, the row
// written from a set's record, readIndex() and the row's size bound all come
// from this table, in its order.
enum class IndexField : std::uint8_t {
  kSeq,
  kTimestamp,  // per camera
  kDisparityPx,
  kDisparitySource,
  kAlignMs,
  kSsim,
  kSsimScale,
  kQualityFlag,
  kFile,  // per camera
  kDisparityExact,
  kDisparityBaseExact,    // the maps' disparity (SetRecord::mapsDisparityPx)
  kDisparityOffsetExact,  // the offset applied on top of them (SetRecord::offsetPx)
  kRawFile,               // per camera
  kLatDeg,                // the set's pose (SetPose): empty when unknown
  kLonDeg,
  kAltMslM,
  kAltAglM,
  kRollDeg,
  kPitchDeg,
  kYawDeg,
  kTelemetryAgeMs,
};
struct IndexColumn {
  enum class When : std::uint8_t { kAlways, kWithSsimScale, kWithRaw, kWithPose };
  IndexField field;
  const char* name;    // per camera: "<name><i><suffix>"
  const char* suffix;  // per camera only, else ""
  bool perCamera;
  When when;
  bool required;         // readIndex() refuses an index without it
  std::size_t maxChars;  // longest value written
};
inline constexpr std::array<IndexColumn, 21> kIndexColumns{{
    {IndexField::kSeq, "seq", "", false, IndexColumn::When::kAlways, true, 24},
    {IndexField::kTimestamp, "t_cam", "_ns", true, IndexColumn::When::kAlways, true, 24},
    {IndexField::kDisparityPx, "disparity_px", "", false, IndexColumn::When::kAlways, true, 40},
    {IndexField::kDisparitySource, "disparity_source", "", false, IndexColumn::When::kAlways, true,
     16},
    {IndexField::kAlignMs, "align_ms", "", false, IndexColumn::When::kAlways, true, 32},
    {IndexField::kSsim, "ssim", "", false, IndexColumn::When::kAlways, false, 24},
    {IndexField::kSsimScale, "ssim_scale", "", false, IndexColumn::When::kWithSsimScale, false, 8},
    {IndexField::kQualityFlag, "quality_flag", "", false, IndexColumn::When::kWithSsimScale, false,
     8},
    {IndexField::kFile, "file_cam", "", true, IndexColumn::When::kAlways, true, 48},
    {IndexField::kDisparityExact, "disparity_exact", "", false, IndexColumn::When::kWithRaw, false,
     32},
    {IndexField::kDisparityBaseExact, "disparity_base_exact", "", false,
     IndexColumn::When::kWithRaw, false, 32},
    {IndexField::kDisparityOffsetExact, "disparity_offset_exact", "", false,
     IndexColumn::When::kWithRaw, false, 32},
    {IndexField::kRawFile, "raw_cam", "", true, IndexColumn::When::kWithRaw, false, 56},
    {IndexField::kLatDeg, "lat_deg", "", false, IndexColumn::When::kWithPose, false, 24},
    {IndexField::kLonDeg, "lon_deg", "", false, IndexColumn::When::kWithPose, false, 24},
    {IndexField::kAltMslM, "alt_msl_m", "", false, IndexColumn::When::kWithPose, false, 24},
    {IndexField::kAltAglM, "alt_agl_m", "", false, IndexColumn::When::kWithPose, false, 24},
    {IndexField::kRollDeg, "roll_deg", "", false, IndexColumn::When::kWithPose, false, 24},
    {IndexField::kPitchDeg, "pitch_deg", "", false, IndexColumn::When::kWithPose, false, 24},
    {IndexField::kYawDeg, "yaw_deg", "", false, IndexColumn::When::kWithPose, false, 24},
    {IndexField::kTelemetryAgeMs, "telemetry_age_ms", "", false, IndexColumn::When::kWithPose,
     false, 24},
}};

bool hasColumn(const IndexLayout& layout, const IndexColumn& column);
std::string columnName(const IndexColumn& column, int camera);
// The header line, with its newline.
std::string indexHeader(const IndexLayout& layout);
// Bytes enough for any row of this layout, with its newline.
std::size_t indexRowBound(const IndexLayout& layout);

// File names of one set's frames, per camera ("<seq>.<ext>").
using FrameFileNames = char[kMaxCameras][24];

// Formats one row (with its newline) into [out, out + size) from the set's
// frames (seq, timestamps) and record; its length, 0 when it does not fit.
// Allocates nothing.
std::size_t formatIndexRow(const IndexLayout& layout, const FrameSet& set, const SetRecord& record,
                           const FrameFileNames& files, const FrameFileNames& rawFiles, char* out,
                           std::size_t size);

// Reads index.csv back (for tools and tests). A torn last line (no newline, or
// fewer columns than the header) is ignored; a malformed line elsewhere is an
// error naming the line and the field. The ssim, ssim_scale, quality_flag,
// disparity_exact, disparity_base_exact, disparity_offset_exact, raw_cam<i>
// and pose columns are optional (raw_cam<i>: one per camera or none).
struct IndexRow {
  std::uint64_t seq = 0;
  std::vector<std::int64_t> timestampsNs;
  double disparityPx = 0.0;
  std::string disparitySource;
  double alignMs = 0.0;
  std::optional<double> ssim;
  std::optional<int> ssimScale;  // column ssim_scale
  bool lowQuality = false;       // column quality_flag == "low"
  std::vector<std::string> files;
  std::optional<double> disparityExact;  // column disparity_exact (bit-exact)
  // Columns disparity_base_exact and disparity_offset_exact (bit-exact): the
  // maps' disparity and the offset on top; disparity_exact is their sum.
  std::optional<double> disparityBaseExact;
  std::optional<double> disparityOffsetExact;
  std::vector<std::string> rawFiles;  // columns raw_cam<i>; empty without them
  SetPose pose;                       // the pose columns; NaN where empty or absent
};
Result<std::vector<IndexRow>> readIndex(const std::filesystem::path& indexCsv);

}  // namespace alignd
