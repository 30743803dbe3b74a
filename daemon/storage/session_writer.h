#pragma once

#include <cstdint>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "daemon/core/frame_set.h"
#include "daemon/core/status.h"

namespace alignd {

enum class ImageFormat : std::uint8_t { kPgm, kTiff, kPng };
const char* toString(ImageFormat format);
Result<ImageFormat> parseImageFormat(const std::string& text);  // "pgm" | "tiff" | "png"

struct StorageOptions {
  std::filesystem::path root;  // the output root; one directory per session under it
  int cameras = 2;
  ImageFormat format = ImageFormat::kPgm;
  int pngLevel = 1;  // 0..9, for kPng
  // Write a false-colour overlay (reference green, camera 1 magenta) of every
  // Nth set as previews/overlay_<seq>.png; 0 = none. The first set always gets
  // one when > 0.
  int previewEvery = 0;
  // Crop of the preview (the valid overlap); empty = whole image.
  cv::Rect previewCrop;
};

struct StorageCounters {
  std::uint64_t setsWritten = 0;
  std::uint64_t filesWritten = 0;
  std::uint64_t bytesWritten = 0;
  std::uint64_t writeErrors = 0;
};

// Writes a recording session: a directory `<root>/<UTC time>-<n>/` holding
// cam<i>/<seq>.<ext> per camera and index.csv with one row per frame set:
//   seq,t_cam0_ns,...,disparity_px,disparity_source,align_ms,file_cam0,...
// A file appears under its final name only when complete (written to a
// temporary name beginning with '.', then renamed); an index row is written
// only after all its files are in place, as one write() of a whole line, so the
// index only ever names files that exist.
//
// Thread safety: one thread (the writer stage) calls everything.
class SessionWriter {
 public:
  // Creates a new session directory (never reuses an existing one).
  static Result<std::unique_ptr<SessionWriter>> open(const StorageOptions& options);
  ~SessionWriter();

  // Writes one aligned set (images from set.frames[0..cameras)). On error
  // nothing of the set stays under a final name and no row is written.
  Status write(const FrameSet& set);
  // Flushes and closes the index. Also done by the destructor.
  Status close();

  const std::filesystem::path& sessionDir() const { return dir_; }
  StorageCounters counters() const { return counters_; }

 private:
  SessionWriter() = default;
  struct Impl;
  std::unique_ptr<Impl> impl_;
  std::filesystem::path dir_;
  StorageCounters counters_;
};

// Reads index.csv back (for tools and tests). A torn last line (no newline, or
// fewer columns than the header) is ignored.
struct IndexRow {
  std::uint64_t seq = 0;
  std::vector<std::int64_t> timestampsNs;
  double disparityPx = 0.0;
  std::string disparitySource;
  double alignMs = 0.0;
  std::vector<std::string> files;
};
Result<std::vector<IndexRow>> readIndex(const std::filesystem::path& indexCsv);

// The false-colour overlay: reference in green, other in magenta (8-bit BGR).
cv::Mat makeOverlay(const cv::Mat& reference, const cv::Mat& other);

}  // namespace alignd
