#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "daemon/core/status.h"

struct libdeflate_compressor;
struct ZSTD_CCtx_s;

namespace alignd {

// Compression inside a TIFF frame file (all lossless: Adobe Deflate through
// libdeflate, zstd through libzstd, with the horizontal-differencing predictor when
// compressed; files libtiff reads).
enum class TiffCodec : std::uint8_t { kNone, kDeflate, kZstd };
const char* toString(TiffCodec codec);
Result<TiffCodec> parseTiffCodec(const std::string& text);  // "none" | "deflate" | "zstd"

// One entry of a TIFF image file directory (a tag with one value that fits
// the entry's 4-byte field). What the file holds is the list of these a
// TiffDirectory is given, written in ascending tag order as TIFF requires.
struct TiffTag {
  enum Type : std::uint16_t { kShort = 3, kLong = 4 };
  std::uint16_t tag = 0;
  Type type = kShort;
  std::uint32_t value = 0;
};

// The tag list of one image file directory, of fixed capacity (no allocation).
class TiffDirectory {
 public:
  static constexpr std::size_t kMaxTags = 24;
  // False when the list is full.
  bool add(std::uint16_t tag, TiffTag::Type type, std::uint32_t value);
  std::size_t size() const { return count_; }
  // Bytes of the header (8) and this directory with its next-directory link.
  std::size_t bytes() const { return 8 + 2 + count_ * 12 + 4; }
  // Writes the header and the directory (host byte order) at `p` (bytes()).
  void write(std::uint8_t* p) const;

 private:
  std::array<TiffTag, kMaxTags> tags_{};
  std::size_t count_ = 0;
};

// Mono 8/16-bit frames as one-strip baseline TIFF in the host's byte order,
// written without libtiff (which allocates about 13 blocks per file:
// TIFFClientOpen, its directory, its codecs' state): the header, one directory,
// the strip right after it. The same tags as libtiff writes for such an
// image, plus Predictor when compressed. Uncompressed, or horizontal
// differencing compressed through libdeflate (Adobe Deflate: a zlib stream,
// as libtiff writes it with libdeflate) or libzstd, whose state (a libdeflate
// compressor per level, a ZSTD_CCtx) is made for the first image and kept for
// the next: after the first image of a size nothing is allocated per image.
// The borrowed frame is never modified (the predictor writes to staging).
//
// Thread safety: not thread-safe; one thread (the writer) uses one encoder.
class TiffEncoder {
 public:
  TiffEncoder() = default;
  TiffEncoder(const TiffEncoder&) = delete;
  TiffEncoder& operator=(const TiffEncoder&) = delete;
  ~TiffEncoder();

  // The file (at data()): its size, 0 on failure (error() says why).
  std::size_t encode(const cv::Mat& image, TiffCodec codec, int level);
  const std::uint8_t* data() const { return buffer_.data(); }
  const char* error() const { return error_ != nullptr ? error_ : "unknown"; }

 private:
  // The directory of `image` with its strip of `stripBytes` at `stripOffset`.
  static TiffDirectory directoryFor(const cv::Mat& image, TiffCodec codec,
                                    std::uint32_t stripOffset, std::uint32_t stripBytes);
  std::size_t compress(const cv::Mat& image, TiffCodec codec, int level, std::uint8_t* strip,
                       std::size_t bound);
  std::size_t fail(const char* why) {
    error_ = why;
    return 0;
  }

  std::vector<std::uint8_t> buffer_;
  std::vector<std::uint8_t> staging_;
  libdeflate_compressor* deflate_ = nullptr;
  int deflateLevel_ = -1;
  ZSTD_CCtx_s* zstd_ = nullptr;
  const char* error_ = nullptr;
};

}  // namespace alignd
