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

// One entry of a TIFF image file directory: a tag, its field type, how many
// values, and where they are: in the entry's 4-byte field when they fit, else
// at `dataOffset` in the directory's own data area.
struct TiffTag {
  enum Type : std::uint16_t {
    kByte = 1,
    kAscii = 2,  // NUL-terminated, the NUL counted
    kShort = 3,
    kLong = 4,
    kRational = 5,  // two LONGs: numerator, denominator
    kUndefined = 7,
    kSRational = 10,  // two SLONGs
  };
  std::uint16_t tag = 0;
  Type type = kShort;
  std::uint32_t count = 0;
  std::array<std::uint8_t, 4> inlineValue{};  // left-justified, host byte order
  std::uint32_t dataOffset = 0;               // into the data area, when bytes() > 4
  std::uint32_t bytes() const;
};

// The tag list of one image file directory and the values that do not fit in
// their entries, of fixed capacity (no allocation). What a file holds is the
// list of these a TiffDirectory is given, written in ascending tag order as TIFF
// requires; each value starts on a word (even) boundary.
class TiffDirectory {
 public:
  static constexpr std::size_t kMaxTags = 32;
  static constexpr std::size_t kMaxDataBytes = 4096;
  // Each is false when the list or the data area is full (the tag is not
  // added, and failed() stays true until clear()).
  // One SHORT or LONG.
  bool add(std::uint16_t tag, TiffTag::Type type, std::uint32_t value);
  // `count` values of `type` from `values` (host byte order; RATIONAL and
  // SRATIONAL: numerator, denominator pairs, 2 x count words).
  bool addValues(std::uint16_t tag, TiffTag::Type type, const void* values, std::uint32_t count);
  // An ASCII value: `text` with its terminating NUL.
  bool addAscii(std::uint16_t tag, const char* text);
  // One or more RATIONALs, each from a value >= 0 as num/den with this
  // denominator (clamped to what 32 bits hold).
  bool addRationals(std::uint16_t tag, const double* values, std::uint32_t count,
                    std::uint32_t denominator);
  bool addSRational(std::uint16_t tag, double value, std::int32_t denominator);
  // Replaces the value of an added one-value SHORT or LONG (offsets known
  // only once the file is laid out); false when there is none.
  bool setValue(std::uint16_t tag, std::uint32_t value);
  // Copies every tag of `other` (with its values) into this list.
  bool append(const TiffDirectory& other);
  void clear();
  bool failed() const { return failed_; }
  std::size_t size() const { return count_; }
  // Bytes of this directory with its next-directory link and its data area.
  std::size_t bytes() const { return 2 + count_ * 12 + 4 + dataBytes_; }
  // Writes the directory at file + at (bytes()), its data area right after its
  // entries, in host byte order; `next` is the next directory's offset (0: none).
  void write(std::uint8_t* file, std::uint32_t at, std::uint32_t next = 0) const;
  // The 8-byte header (host byte order) pointing at the first directory.
  static void writeHeader(std::uint8_t* file, std::uint32_t firstDirectory);

 private:
  bool addRaw(std::uint16_t tag, TiffTag::Type type, std::uint32_t count, const void* data,
              std::uint32_t bytes);
  std::array<TiffTag, kMaxTags> tags_{};
  std::size_t count_ = 0;
  std::array<std::uint8_t, kMaxDataBytes> data_{};
  std::uint32_t dataBytes_ = 0;
  bool failed_ = false;
};

// What a file holds besides its image: tags for the image's own directory
// (IFD0), and sub-directories (EXIF, GPS) each linked from IFD0 by a LONG
// pointer tag. Borrowed by encode() for the call.
struct TiffExtras {
  struct SubDirectory {
    std::uint16_t pointerTag = 0;  // e.g. 34665 ExifIFD, 34853 GPSInfo
    const TiffDirectory* directory = nullptr;
  };
  const TiffDirectory* tags = nullptr;  // added to IFD0; may be null
  std::array<SubDirectory, 4> sub{};
  std::size_t subCount = 0;
};

// Mono 8/16-bit frames as one-strip baseline TIFF in the host's byte order,
// written without libtiff (which allocates about 13 blocks per file:
// TIFFClientOpen, its directory, its codecs' state): the header, the image's
// directory, the extras' sub-directories, then the strip (on a 4-byte
// boundary). The same tags as libtiff writes for such an image, plus
// XResolution/YResolution/ResolutionUnit (baseline requires them) and
// Predictor when compressed. Uncompressed, or horizontal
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
  // `extras` (may be null) adds tags to the image's directory and sub-directories.
  std::size_t encode(const cv::Mat& image, TiffCodec codec, int level,
                     const TiffExtras* extras = nullptr);
  const std::uint8_t* data() const { return buffer_.data(); }
  const char* error() const { return error_ != nullptr ? error_ : "unknown"; }

 private:
  // Fills ifd0_ for `image` (the strip's offset and size set later), with the
  // extras' tags and sub-directory pointers.
  bool buildDirectory(const cv::Mat& image, TiffCodec codec, const TiffExtras* extras);
  std::size_t compress(const cv::Mat& image, TiffCodec codec, int level, std::uint8_t* strip,
                       std::size_t bound);
  std::size_t fail(const char* why) {
    error_ = why;
    return 0;
  }

  TiffDirectory ifd0_;
  std::vector<std::uint8_t> buffer_;
  std::vector<std::uint8_t> staging_;
  libdeflate_compressor* deflate_ = nullptr;
  int deflateLevel_ = -1;
  ZSTD_CCtx_s* zstd_ = nullptr;
  const char* error_ = nullptr;
};

}  // namespace alignd
