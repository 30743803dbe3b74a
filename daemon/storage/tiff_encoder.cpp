#include "daemon/storage/tiff_encoder.h"

#include <libdeflate.h>
#include <zstd.h>

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstring>

namespace alignd {

const char* toString(TiffCodec codec) {
  switch (codec) {
    case TiffCodec::kNone:
      return "none";
    case TiffCodec::kDeflate:
      return "deflate";
    case TiffCodec::kZstd:
      return "zstd";
  }
  return "unknown";
}

Result<TiffCodec> parseTiffCodec(const std::string& text) {
  if (text == "none") return TiffCodec::kNone;
  if (text == "deflate") return TiffCodec::kDeflate;
  if (text == "zstd") return TiffCodec::kZstd;
  return Status::error("TIFF compression '" + text + "' is not one of none, deflate, zstd");
}

namespace {

// Baseline TIFF tags (TIFF 6.0, section 8) and the values alignd writes.
constexpr std::uint16_t kImageWidth = 256;
constexpr std::uint16_t kImageLength = 257;
constexpr std::uint16_t kBitsPerSample = 258;
constexpr std::uint16_t kCompression = 259;
constexpr std::uint16_t kPhotometric = 262;
constexpr std::uint16_t kStripOffsets = 273;
constexpr std::uint16_t kSamplesPerPixel = 277;
constexpr std::uint16_t kRowsPerStrip = 278;
constexpr std::uint16_t kStripByteCounts = 279;
constexpr std::uint16_t kXResolution = 282;
constexpr std::uint16_t kYResolution = 283;
constexpr std::uint16_t kPlanarConfig = 284;
constexpr std::uint16_t kResolutionUnit = 296;
constexpr std::uint16_t kPredictor = 317;

constexpr std::uint16_t kCompressionNone = 1;
constexpr std::uint16_t kCompressionAdobeDeflate = 8;
constexpr std::uint16_t kCompressionZstd = 50000;
constexpr std::uint16_t kPhotometricMinIsBlack = 1;
constexpr std::uint16_t kPlanarContiguous = 1;
constexpr std::uint16_t kPredictorHorizontal = 2;
constexpr std::uint16_t kResolutionUnitNone = 1;

// Horizontal differencing (TIFF Predictor 2) of one row of `n` samples.
template <typename T>
void differenceRow(const T* in, T* out, int n) {
  if (n <= 0) return;
  out[0] = in[0];
  for (int x = 1; x < n; ++x) out[x] = static_cast<T>(in[x] - in[x - 1]);
}

}  // namespace

std::uint32_t TiffTag::bytes() const {
  std::uint32_t size = 1;
  switch (type) {
    case kByte:
    case kAscii:
    case kUndefined:
      size = 1;
      break;
    case kShort:
      size = 2;
      break;
    case kLong:
      size = 4;
      break;
    case kRational:
    case kSRational:
      size = 8;
      break;
  }
  return size * count;
}

bool TiffDirectory::addRaw(std::uint16_t tag, TiffTag::Type type, std::uint32_t count,
                           const void* data, std::uint32_t bytes) {
  if (count_ == kMaxTags) return !(failed_ = true);
  TiffTag t;
  t.tag = tag;
  t.type = type;
  t.count = count;
  if (bytes <= 4) {
    std::memcpy(t.inlineValue.data(), data, bytes);
  } else {
    const std::uint32_t padded = (bytes + 1u) & ~1u;  // the next value on a word boundary
    if (dataBytes_ + padded > kMaxDataBytes) return !(failed_ = true);
    std::memcpy(data_.data() + dataBytes_, data, bytes);
    if (padded != bytes) data_[dataBytes_ + bytes] = 0;
    t.dataOffset = dataBytes_;
    dataBytes_ += padded;
  }
  tags_[count_++] = t;
  return true;
}

bool TiffDirectory::add(std::uint16_t tag, TiffTag::Type type, std::uint32_t value) {
  if (type == TiffTag::kShort) {
    const auto v = static_cast<std::uint16_t>(value);
    return addRaw(tag, type, 1, &v, 2);
  }
  return addRaw(tag, TiffTag::kLong, 1, &value, 4);
}

bool TiffDirectory::addValues(std::uint16_t tag, TiffTag::Type type, const void* values,
                              std::uint32_t count) {
  TiffTag probe;
  probe.type = type;
  probe.count = count;
  return addRaw(tag, type, count, values, probe.bytes());
}

bool TiffDirectory::addAscii(std::uint16_t tag, const char* text) {
  const auto n = static_cast<std::uint32_t>(std::strlen(text) + 1);
  return addRaw(tag, TiffTag::kAscii, n, text, n);
}

bool TiffDirectory::addRationals(std::uint16_t tag, const double* values, std::uint32_t count,
                                 std::uint32_t denominator) {
  constexpr std::uint32_t kMaxValues = 8;
  if (count > kMaxValues || denominator == 0) return !(failed_ = true);
  std::array<std::uint32_t, 2 * kMaxValues> words{};
  for (std::uint32_t i = 0; i < count; ++i) {
    const double scaled = std::round(values[i] * static_cast<double>(denominator));
    words[2 * i] = scaled <= 0.0            ? 0u
                   : scaled >= 4294967295.0 ? 0xFFFFFFFFu
                                            : static_cast<std::uint32_t>(scaled);
    words[2 * i + 1] = denominator;
  }
  return addRaw(tag, TiffTag::kRational, count, words.data(), 8 * count);
}

bool TiffDirectory::addSRational(std::uint16_t tag, double value, std::int32_t denominator) {
  if (denominator <= 0) return !(failed_ = true);
  const double scaled = std::round(value * static_cast<double>(denominator));
  const std::array<std::int32_t, 2> words{scaled <= -2147483647.0 ? -2147483647
                                          : scaled >= 2147483647.0
                                              ? 2147483647
                                              : static_cast<std::int32_t>(scaled),
                                          denominator};
  return addRaw(tag, TiffTag::kSRational, 1, words.data(), 8);
}

bool TiffDirectory::setValue(std::uint16_t tag, std::uint32_t value) {
  for (std::size_t i = 0; i < count_; ++i) {
    TiffTag& t = tags_[i];
    if (t.tag != tag || t.count != 1) continue;
    if (t.type == TiffTag::kShort) {
      const auto v = static_cast<std::uint16_t>(value);
      std::memcpy(t.inlineValue.data(), &v, 2);
      return true;
    }
    if (t.type == TiffTag::kLong) {
      std::memcpy(t.inlineValue.data(), &value, 4);
      return true;
    }
  }
  return false;
}

bool TiffDirectory::append(const TiffDirectory& other) {
  for (std::size_t i = 0; i < other.count_; ++i) {
    const TiffTag& t = other.tags_[i];
    const std::uint32_t n = t.bytes();
    const std::uint8_t* data = n <= 4 ? t.inlineValue.data() : other.data_.data() + t.dataOffset;
    if (!addRaw(t.tag, t.type, t.count, data, n)) return false;
  }
  return true;
}

void TiffDirectory::clear() {
  count_ = 0;
  dataBytes_ = 0;
  failed_ = false;
}

void TiffDirectory::writeHeader(std::uint8_t* file, std::uint32_t firstDirectory) {
  const bool little = std::endian::native == std::endian::little;
  file[0] = little ? 'I' : 'M';
  file[1] = little ? 'I' : 'M';
  const std::uint16_t magic = 42;
  std::memcpy(file + 2, &magic, 2);
  std::memcpy(file + 4, &firstDirectory, 4);
}

void TiffDirectory::write(std::uint8_t* file, std::uint32_t at, std::uint32_t next) const {
  std::uint8_t* p = file + at;
  auto put16 = [&](std::uint16_t v) {
    std::memcpy(p, &v, 2);
    p += 2;
  };
  auto put32 = [&](std::uint32_t v) {
    std::memcpy(p, &v, 4);
    p += 4;
  };
  std::array<TiffTag, kMaxTags> sorted = tags_;
  std::sort(sorted.begin(), sorted.begin() + static_cast<std::ptrdiff_t>(count_),
            [](const TiffTag& a, const TiffTag& b) { return a.tag < b.tag; });
  const auto dataAt = static_cast<std::uint32_t>(at + 2 + count_ * 12 + 4);
  put16(static_cast<std::uint16_t>(count_));
  for (std::size_t i = 0; i < count_; ++i) {
    const TiffTag& t = sorted[i];
    put16(t.tag);
    put16(t.type);
    put32(t.count);
    if (t.bytes() <= 4) {
      std::memcpy(p, t.inlineValue.data(), 4);
      p += 4;
    } else {
      put32(dataAt + t.dataOffset);
    }
  }
  put32(next);
  std::memcpy(p, data_.data(), dataBytes_);
}

TiffEncoder::~TiffEncoder() {
  libdeflate_free_compressor(deflate_);
  ZSTD_freeCCtx(zstd_);
}

bool TiffEncoder::buildDirectory(const cv::Mat& image, TiffCodec codec, const TiffExtras* extras) {
  const auto rows = static_cast<std::uint32_t>(image.rows);
  const std::uint16_t compression = codec == TiffCodec::kZstd      ? kCompressionZstd
                                    : codec == TiffCodec::kDeflate ? kCompressionAdobeDeflate
                                                                   : kCompressionNone;
  TiffDirectory& d = ifd0_;
  d.clear();
  d.add(kImageWidth, TiffTag::kLong, static_cast<std::uint32_t>(image.cols));
  d.add(kImageLength, TiffTag::kLong, rows);
  d.add(kBitsPerSample, TiffTag::kShort, image.depth() == CV_16U ? 16 : 8);
  d.add(kCompression, TiffTag::kShort, compression);
  d.add(kPhotometric, TiffTag::kShort, kPhotometricMinIsBlack);
  d.add(kStripOffsets, TiffTag::kLong, 0);
  d.add(kSamplesPerPixel, TiffTag::kShort, 1);
  d.add(kRowsPerStrip, TiffTag::kLong, rows);
  d.add(kStripByteCounts, TiffTag::kLong, 0);
  // Baseline requires a resolution; a camera frame has no physical one: one
  // pixel per unit, no absolute unit (square pixels).
  const double one = 1.0;
  d.addRationals(kXResolution, &one, 1, 1);
  d.addRationals(kYResolution, &one, 1, 1);
  d.add(kPlanarConfig, TiffTag::kShort, kPlanarContiguous);
  d.add(kResolutionUnit, TiffTag::kShort, kResolutionUnitNone);
  if (codec != TiffCodec::kNone) d.add(kPredictor, TiffTag::kShort, kPredictorHorizontal);
  if (extras != nullptr) {
    if (extras->tags != nullptr) d.append(*extras->tags);
    for (std::size_t i = 0; i < extras->subCount && i < extras->sub.size(); ++i) {
      d.add(extras->sub[i].pointerTag, TiffTag::kLong, 0);
    }
  }
  return !d.failed();
}

std::size_t TiffEncoder::encode(const cv::Mat& image, TiffCodec codec, int level,
                                const TiffExtras* extras) {
  error_ = nullptr;
  const std::size_t rowBytes = static_cast<std::size_t>(image.cols) * image.elemSize();
  const std::size_t dataBytes = rowBytes * static_cast<std::size_t>(image.rows);
  if (!buildDirectory(image, codec, extras)) return fail("too many TIFF tags or tag values");
  // Layout: header, IFD0 and its values, each sub-directory and its values, the strip.
  const std::size_t subCount =
      extras != nullptr ? std::min(extras->subCount, extras->sub.size()) : 0;
  std::array<std::uint32_t, 4> subAt{};
  std::size_t offset = 8 + ifd0_.bytes();
  for (std::size_t i = 0; i < subCount; ++i) {
    const TiffDirectory* sub = extras->sub[i].directory;
    if (sub == nullptr || sub->failed()) return fail("a TIFF sub-directory is missing or full");
    subAt[i] = static_cast<std::uint32_t>(offset);
    offset += sub->bytes();
    ifd0_.setValue(extras->sub[i].pointerTag, subAt[i]);
  }
  const std::size_t directoriesEnd = offset;
  offset = (offset + 3u) & ~std::size_t{3};  // the strip on a 4-byte boundary
  std::size_t bound = dataBytes;
  if (codec == TiffCodec::kZstd) bound = ZSTD_compressBound(dataBytes);
  if (codec == TiffCodec::kDeflate) {
    if (deflate_ == nullptr || deflateLevel_ != level) {
      libdeflate_free_compressor(deflate_);
      deflate_ = libdeflate_alloc_compressor(level);
      deflateLevel_ = level;
    }
    if (deflate_ == nullptr) return fail("libdeflate: cannot make a compressor");
    bound = libdeflate_zlib_compress_bound(deflate_, dataBytes);
  }
  if (bound > 0xFFFFFFFFu - offset) return fail("image too large for a TIFF strip");
  if (buffer_.size() < offset + bound) buffer_.resize(offset + bound);
  std::uint8_t* strip = buffer_.data() + offset;
  std::size_t stripBytes = dataBytes;
  if (codec == TiffCodec::kNone) {
    for (int y = 0; y < image.rows; ++y) {
      std::memcpy(strip + rowBytes * static_cast<std::size_t>(y), image.ptr(y), rowBytes);
    }
  } else {
    stripBytes = compress(image, codec, level, strip, bound);
    if (stripBytes == 0) return 0;
  }
  ifd0_.setValue(kStripOffsets, static_cast<std::uint32_t>(offset));
  ifd0_.setValue(kStripByteCounts, static_cast<std::uint32_t>(stripBytes));
  std::uint8_t* file = buffer_.data();
  TiffDirectory::writeHeader(file, 8);
  ifd0_.write(file, 8);
  for (std::size_t i = 0; i < subCount; ++i) extras->sub[i].directory->write(file, subAt[i]);
  std::memset(file + directoriesEnd, 0, offset - directoriesEnd);  // the padding before the strip
  return offset + stripBytes;
}

std::size_t TiffEncoder::compress(const cv::Mat& image, TiffCodec codec, int level,
                                  std::uint8_t* strip, std::size_t bound) {
  const std::size_t rowBytes = static_cast<std::size_t>(image.cols) * image.elemSize();
  const std::size_t dataBytes = rowBytes * static_cast<std::size_t>(image.rows);
  if (staging_.size() < dataBytes) staging_.resize(dataBytes);
  for (int y = 0; y < image.rows; ++y) {
    std::uint8_t* out = staging_.data() + rowBytes * static_cast<std::size_t>(y);
    if (image.depth() == CV_16U) {
      differenceRow(image.ptr<std::uint16_t>(y), reinterpret_cast<std::uint16_t*>(out), image.cols);
    } else {
      differenceRow(image.ptr<std::uint8_t>(y), out, image.cols);
    }
  }
  if (codec == TiffCodec::kZstd) {
    if (zstd_ == nullptr) zstd_ = ZSTD_createCCtx();
    if (zstd_ == nullptr) return fail("zstd: cannot create a compression context");
    const std::size_t n = ZSTD_compressCCtx(zstd_, strip, bound, staging_.data(), dataBytes, level);
    if (ZSTD_isError(n) != 0U) return fail(ZSTD_getErrorName(n));
    return n;
  }
  const std::size_t n =
      libdeflate_zlib_compress(deflate_, staging_.data(), dataBytes, strip, bound);
  if (n == 0) return fail("libdeflate: the strip did not fit its bound");
  return n;
}

}  // namespace alignd
