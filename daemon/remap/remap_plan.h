#pragma once

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <vector>

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

namespace alignd {

// The compact form of a fixed-point remap map that FastRemapper runs on, and
// the exact scalar definition of one output pixel that every path must match.
//
// Geometry. Output rows are cut into chunks of four 128-bit blocks. A block
// holds 8 output pixels for 8-bit images (16-bit intermediate lanes) or 4 for
// 16-bit images (32-bit lanes). Block k of a chunk reads the 16 source bytes at
// byte offset 8 * k from the chunk's window start (srcX, srcY), in source row
// srcY, srcY + 1 and, when the chunk steps down one source row, srcY + 2. On a
// 512-bit machine the four windows come from one 64-byte load and a 64-bit lane
// permute, on 256-bit from two loads, on 128-bit from four.
//
// Per-pixel code (uint16): bits 0-4 fx, 5-9 fy (OpenCV's table index), bit 10
// "one row down" (dy), bits 11-14 the pixel's column inside its block window
// (lx, in pixels), bit 15 "treat as zero" (the pixel is entirely outside the
// source, or needs a border tap and is recomputed by the scalar fixup).
//
// Arithmetic: the two depths follow cv::remap's two different code paths.
// 8-bit: OpenCV's fixed-point table for INTER_BITS = 5, weights
// (32 - fx)(32 - fy)·32, fx(32 - fy)·32, ... (entry 0 saturates to
// {32767, 0, 0, 1}, which cannot change an 8-bit result), sum rounded as
// (sum + 16384) >> 15. The fast path evaluates it separably in integers (exact).
// 16-bit: cv::remap has no fixed-point path for CV_16U; it uses its float
// table (exact products of (1 - fx/32), fx/32, ...) and a float sum
// ((p00 w00 + p01 w01) + p10 w10) + p11 w11, each step rounded to float, then
// rounds half to even (cvRound). Whether those steps are fused into FMAs is
// decided by the compiler that built OpenCV, not by the ISO rules: Debian's
// arm64 OpenCV (GCC's default -ffp-contract=fast, FMA in the base ISA) computes
// fma(p11, w11, fma(p10, w10, fma(p00, w00, p01 w01))), its amd64 build rounds
// every product and sum. openCvFloatSum() finds out which one the linked
// cv::remap does; both paths do exactly that (the library is built with
// -ffp-contract=off so this compiler fuses nothing on its own).
// Source taps outside the image read as 0 on both paths.
enum class FloatSum : std::uint8_t {
  kSeparate,  // ((p00 w00 + p01 w01) + p10 w10) + p11 w11, every step rounded
  kFused,     // fma(p11, w11, fma(p10, w10, fma(p00, w00, p01 w01)))
};

// How the cv::remap this program runs sums 16-bit pixels: found once, by
// running it on pixels where the two sums round to different grey levels.
FloatSum openCvFloatSum();

struct RemapPlan {
  enum class ChunkKind : std::uint8_t {
    kZero,  // every pixel entirely outside the source: the output is 0
    kFast,  // window path, then scalar fixup of the pixels in fixupMask
    kSlow,  // scalar path for every pixel
  };
  struct Chunk {
    std::int32_t srcX = 0;        // window start, source pixels (may be < 0)
    std::int32_t srcY = 0;        // first source row
    std::uint32_t fixupMask = 0;  // pixels recomputed by the scalar path
    ChunkKind kind = ChunkKind::kSlow;
    std::uint8_t rows = 2;  // source rows read: 2, or 3 when some dy is set
  };

  static constexpr int kBlocksPerChunk = 4;
  static constexpr int kWindowBytes = 16;
  static constexpr int kBlockStrideBytes = 8;
  // Bytes read from each source row past the window start, on any target.
  static constexpr int kMaxReadBytes = 64;

  static constexpr std::uint16_t kDyBit = 1u << 10;
  static constexpr int kLxShift = 11;
  static constexpr std::uint16_t kZeroBit = 1u << 15;

  cv::Size outputSize;
  cv::Size sourceSize;
  int elemSize = 1;                         // bytes per source pixel: 1 or 2
  FloatSum floatSum = FloatSum::kSeparate;  // 16-bit images: as openCvFloatSum()
  int blockPx = 8;                          // output pixels per block
  int chunkPx = 32;                         // output pixels per chunk
  int chunksPerRow = 0;
  std::vector<Chunk> chunks;         // outputSize.height * chunksPerRow
  std::vector<std::uint16_t> codes;  // per chunk pixel, chunk-major within a row
  cv::Mat xy;                        // CV_16SC2 copy of the original map (scalar path)
  cv::Mat fraction;                  // CV_16UC1, already masked to 10 bits

  // Where a chunk may take a disparity offset (remap_offset.h) on the window
  // path: every pixel inside the source at least `margin` whole pixels from
  // its edges (taps included; -1: not every pixel is inside), and the
  // block offset's fraction (1/32 px) below xCarryLimit / yCarryLimit, so that
  // no pixel's carry leaves the 16-byte window or needs a fourth source row.
  // Zero chunks: `margin` is how far every pixel is outside. Anything else
  // goes through the scalar path on the shifted positions.
  struct OffsetLimits {
    std::int16_t margin = -1;
    std::uint8_t xCarryLimit = 0;
    std::uint8_t yCarryLimit = 0;
  };
  std::vector<OffsetLimits> offsetLimits;  // per chunk
  // ∂src/∂d per offset block (CV_32FC2, remap_offset.h); empty: the map does
  // not move with the disparity and an offset leaves it as it is.
  cv::Mat dSrcDd;

  // Counts for tests and benchmarks.
  std::size_t zeroChunks = 0, fastChunks = 0, slowChunks = 0, fixupPixels = 0;

  // Cuts the map. xy CV_16SC2, fraction CV_16UC1 of the same size; elemSize 1 or 2.
  // dSrcDd: as the member (may be empty).
  static RemapPlan build(const cv::Mat& xy, const cv::Mat& fraction, cv::Size sourceSize,
                         int elemSize, const cv::Mat& dSrcDd = cv::Mat());
};

// OpenCV's INTER_LINEAR fixed-point weights for table index `index` (0..1023),
// as the 8-bit path uses them.
struct BilinearWeights {
  int w00, w01, w10, w11;
};
inline BilinearWeights bilinearWeights(unsigned index) {
  const int fx = static_cast<int>(index & 31u);
  const int fy = static_cast<int>((index >> 5) & 31u);
  if (fx == 0 && fy == 0) return {32767, 0, 0, 1};  // cv's saturated entry 0
  return {(32 - fx) * (32 - fy) * 32, fx * (32 - fy) * 32, (32 - fx) * fy * 32, fx * fy * 32};
}

// OpenCV's INTER_LINEAR float weights for table index `index`, as the 16-bit
// path uses them (every product is exact in float).
struct BilinearWeightsF {
  float w00, w01, w10, w11;
};
inline BilinearWeightsF bilinearWeightsF(unsigned index) {
  const float fx = static_cast<float>(index & 31u) * (1.0f / 32.0f);
  const float fy = static_cast<float>((index >> 5) & 31u) * (1.0f / 32.0f);
  return {(1.0f - fy) * (1.0f - fx), (1.0f - fy) * fx, fy * (1.0f - fx), fy * fx};
}

// cv::remap's 16-bit bilinear sum before rounding.
inline float bilinearSumF(float p00, float p01, float p10, float p11, const BilinearWeightsF& w,
                          FloatSum sum) {
  if (sum == FloatSum::kFused) {
    return std::fma(p11, w.w11, std::fma(p10, w.w10, std::fma(p00, w.w00, p01 * w.w01)));
  }
  float t = p00 * w.w00;
  t = t + p01 * w.w01;
  t = t + p10 * w.w10;
  return t + p11 * w.w11;
}

// One output pixel exactly as cv::remap computes it (BORDER_CONSTANT 0).
template <typename T>
inline T remapPixelScalar(const std::uint8_t* src, std::size_t step, int width, int height, int sx,
                          int sy, unsigned index, FloatSum floatSum) {
  static_assert(sizeof(T) == 1 || sizeof(T) == 2);
  if (sx >= width || sx + 1 < 0 || sy >= height || sy + 1 < 0) return T(0);
  const auto at = [&](int x, int y) -> int {
    if (x < 0 || x >= width || y < 0 || y >= height) return 0;
    return reinterpret_cast<const T*>(src + static_cast<std::size_t>(y) * step)[x];
  };
  if constexpr (sizeof(T) == 1) {
    const BilinearWeights w = bilinearWeights(index);
    const int sum = at(sx, sy) * w.w00 + at(sx + 1, sy) * w.w01 + at(sx, sy + 1) * w.w10 +
                    at(sx + 1, sy + 1) * w.w11;
    const int v = (sum + 16384) >> 15;
    return static_cast<T>(v < 0 ? 0 : (v > 255 ? 255 : v));
  } else {
    const float t =
        bilinearSumF(static_cast<float>(at(sx, sy)), static_cast<float>(at(sx + 1, sy)),
                     static_cast<float>(at(sx, sy + 1)), static_cast<float>(at(sx + 1, sy + 1)),
                     bilinearWeightsF(index), floatSum);
    const long v = std::lrint(t);  // round half to even, as cvRound
    return static_cast<T>(v < 0 ? 0 : (v > 65535 ? 65535 : v));
  }
}

}  // namespace alignd
