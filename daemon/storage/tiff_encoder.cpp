#include "daemon/storage/tiff_encoder.h"

#include <libdeflate.h>
#include <zstd.h>

#include <algorithm>
#include <bit>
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
constexpr std::uint16_t kPlanarConfig = 284;
constexpr std::uint16_t kPredictor = 317;

constexpr std::uint16_t kCompressionNone = 1;
constexpr std::uint16_t kCompressionAdobeDeflate = 8;
constexpr std::uint16_t kCompressionZstd = 50000;
constexpr std::uint16_t kPhotometricMinIsBlack = 1;
constexpr std::uint16_t kPlanarContiguous = 1;
constexpr std::uint16_t kPredictorHorizontal = 2;

// Horizontal differencing (TIFF Predictor 2) of one row of `n` samples.
template <typename T>
void differenceRow(const T* in, T* out, int n) {
  if (n <= 0) return;
  out[0] = in[0];
  for (int x = 1; x < n; ++x) out[x] = static_cast<T>(in[x] - in[x - 1]);
}

}  // namespace

bool TiffDirectory::add(std::uint16_t tag, TiffTag::Type type, std::uint32_t value) {
  if (count_ == kMaxTags) return false;
  tags_[count_++] = TiffTag{tag, type, value};
  return true;
}

void TiffDirectory::write(std::uint8_t* p) const {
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
  const bool little = std::endian::native == std::endian::little;
  *p++ = little ? 'I' : 'M';
  *p++ = little ? 'I' : 'M';
  put16(42);
  put32(8);  // the directory right after the header
  put16(static_cast<std::uint16_t>(count_));
  for (std::size_t i = 0; i < count_; ++i) {
    const TiffTag& t = sorted[i];
    put16(t.tag);
    put16(t.type);
    put32(1);
    if (t.type == TiffTag::kShort) {
      put16(static_cast<std::uint16_t>(t.value));  // left-justified in the 4-byte field
      put16(0);
    } else {
      put32(t.value);
    }
  }
  put32(0);  // no next directory
}

TiffEncoder::~TiffEncoder() {
  libdeflate_free_compressor(deflate_);
  ZSTD_freeCCtx(zstd_);
}

TiffDirectory TiffEncoder::directoryFor(const cv::Mat& image, TiffCodec codec,
                                        std::uint32_t stripOffset, std::uint32_t stripBytes) {
  const auto rows = static_cast<std::uint32_t>(image.rows);
  const std::uint16_t compression = codec == TiffCodec::kZstd      ? kCompressionZstd
                                    : codec == TiffCodec::kDeflate ? kCompressionAdobeDeflate
                                                                   : kCompressionNone;
  TiffDirectory d;
  d.add(kImageWidth, TiffTag::kLong, static_cast<std::uint32_t>(image.cols));
  d.add(kImageLength, TiffTag::kLong, rows);
  d.add(kBitsPerSample, TiffTag::kShort, image.depth() == CV_16U ? 16 : 8);
  d.add(kCompression, TiffTag::kShort, compression);
  d.add(kPhotometric, TiffTag::kShort, kPhotometricMinIsBlack);
  d.add(kStripOffsets, TiffTag::kLong, stripOffset);
  d.add(kSamplesPerPixel, TiffTag::kShort, 1);
  d.add(kRowsPerStrip, TiffTag::kLong, rows);
  d.add(kStripByteCounts, TiffTag::kLong, stripBytes);
  d.add(kPlanarConfig, TiffTag::kShort, kPlanarContiguous);
  if (codec != TiffCodec::kNone) d.add(kPredictor, TiffTag::kShort, kPredictorHorizontal);
  return d;
}

std::size_t TiffEncoder::encode(const cv::Mat& image, TiffCodec codec, int level) {
  error_ = nullptr;
  const std::size_t rowBytes = static_cast<std::size_t>(image.cols) * image.elemSize();
  const std::size_t dataBytes = rowBytes * static_cast<std::size_t>(image.rows);
  // The directory's size does not depend on the values: learn it first.
  const std::size_t offset = directoryFor(image, codec, 0, 0).bytes();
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
  directoryFor(image, codec, static_cast<std::uint32_t>(offset),
               static_cast<std::uint32_t>(stripBytes))
      .write(buffer_.data());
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
