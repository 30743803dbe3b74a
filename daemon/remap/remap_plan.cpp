#include "daemon/remap/remap_plan.h"

#include <algorithm>
#include <climits>
#include <cstdint>

namespace alignd {
namespace {

FloatSum probeFloatSum() {
  // Pixels (four taps and a table index, from a fixed sequence) whose two sums
  // round differently, one 2x2 patch each, remapped by cv::remap.
  constexpr int kCases = 8;
  cv::Mat src(2, 2 * kCases, CV_16UC1);
  cv::Mat xy(1, kCases, CV_16SC2);
  cv::Mat fraction(1, kCases, CV_16UC1);
  std::uint16_t fused[kCases] = {};
  std::uint32_t state = 12345u;
  const auto next = [&state] {
    state = state * 1664525u + 1013904223u;
    return state >> 16;
  };
  int found = 0;
  for (int tries = 0; found < kCases && tries < (1 << 22); ++tries) {
    const float p[4] = {static_cast<float>(next()), static_cast<float>(next()),
                        static_cast<float>(next()), static_cast<float>(next())};
    const unsigned index = next() & 1023u;
    const BilinearWeightsF w = bilinearWeightsF(index);
    const long a = std::lrint(bilinearSumF(p[0], p[1], p[2], p[3], w, FloatSum::kSeparate));
    const long b = std::lrint(bilinearSumF(p[0], p[1], p[2], p[3], w, FloatSum::kFused));
    if (a == b) continue;
    for (int k = 0; k < 4; ++k) {
      src.at<std::uint16_t>(k / 2, 2 * found + k % 2) = static_cast<std::uint16_t>(p[k]);
    }
    xy.at<cv::Vec2s>(0, found) = cv::Vec2s(static_cast<short>(2 * found), 0);
    fraction.at<std::uint16_t>(0, found) = static_cast<std::uint16_t>(index);
    fused[found] = static_cast<std::uint16_t>(b);
    ++found;
  }
  if (found < kCases) return FloatSum::kSeparate;
  cv::Mat out;
  cv::remap(src, out, xy, fraction, cv::INTER_LINEAR, cv::BORDER_CONSTANT, 0);
  for (int i = 0; i < kCases; ++i) {
    if (out.at<std::uint16_t>(0, i) != fused[i]) return FloatSum::kSeparate;
  }
  return FloatSum::kFused;
}

}  // namespace

FloatSum openCvFloatSum() {
  static const FloatSum sum = probeFloatSum();
  return sum;
}

RemapPlan RemapPlan::build(const cv::Mat& xy, const cv::Mat& fraction, cv::Size sourceSize,
                           int elemSize, const cv::Mat& dSrcDd) {
  CV_Assert(xy.type() == CV_16SC2 && fraction.type() == CV_16UC1 && xy.size() == fraction.size());
  CV_Assert(elemSize == 1 || elemSize == 2);

  RemapPlan plan;
  plan.outputSize = xy.size();
  plan.sourceSize = sourceSize;
  plan.elemSize = elemSize;
  if (elemSize == 2) plan.floatSum = openCvFloatSum();
  plan.blockPx = kWindowBytes / (2 * elemSize);  // one intermediate lane per output pixel
  plan.chunkPx = kBlocksPerChunk * plan.blockPx;
  plan.chunksPerRow = plan.outputSize.width / plan.chunkPx;
  plan.xy = xy.clone();
  if (!dSrcDd.empty()) plan.dSrcDd = dSrcDd.clone();
  cv::bitwise_and(fraction, cv::Scalar(cv::INTER_TAB_SIZE2 - 1), plan.fraction);

  const int windowPx = kWindowBytes / elemSize;
  const int maxLx = windowPx - 2;  // both horizontal taps inside the 16-byte window
  const int width = sourceSize.width;
  const int height = sourceSize.height;
  const int rows = plan.outputSize.height;
  const int cpr = plan.chunksPerRow;
  const int chunkPx = plan.chunkPx;
  plan.chunks.resize(static_cast<std::size_t>(rows) * static_cast<std::size_t>(cpr));
  plan.codes.assign(plan.chunks.size() * static_cast<std::size_t>(chunkPx), kZeroBit);
  plan.offsetLimits.resize(plan.chunks.size());

  for (int y = 0; y < rows; ++y) {
    const cv::Vec2s* pxy = plan.xy.ptr<cv::Vec2s>(y);
    const std::uint16_t* pf = plan.fraction.ptr<std::uint16_t>(y);
    for (int c = 0; c < cpr; ++c) {
      const std::size_t chunkIndex =
          static_cast<std::size_t>(y) * static_cast<std::size_t>(cpr) + static_cast<std::size_t>(c);
      Chunk& chunk = plan.chunks[chunkIndex];
      std::uint16_t* codes = plan.codes.data() + chunkIndex * static_cast<std::size_t>(chunkPx);
      const int x0 = c * chunkPx;
      int minY = INT_MAX, maxY = INT_MIN, minX = INT_MAX, maxX = INT_MIN;
      bool anyInside = false;
      bool allOutside = true;
      std::uint32_t fixup = 0;
      for (int i = 0; i < chunkPx; ++i) {
        const int sx = pxy[x0 + i][0];
        const int sy = pxy[x0 + i][1];
        const bool outside = sx >= width || sx + 1 < 0 || sy >= height || sy + 1 < 0;
        const bool inside = sx >= 0 && sx + 1 < width && sy >= 0 && sy + 1 < height;
        if (inside) {
          const int rel = sx - plan.blockPx * (i / plan.blockPx);
          minX = std::min(minX, rel);
          maxX = std::max(maxX, rel);
          minY = std::min(minY, sy);
          maxY = std::max(maxY, sy);
          anyInside = true;
          allOutside = false;
        } else if (!outside) {
          fixup |= 1u << i;  // a border pixel: some taps inside, some read as 0
          allOutside = false;
        }
      }
      if (allOutside) {
        // How far every pixel is outside: the least, over the pixels, of the
        // largest distance by which one of its coordinates is out.
        int far = INT16_MAX;
        for (int i = 0; i < chunkPx; ++i) {
          const int sx = pxy[x0 + i][0];
          const int sy = pxy[x0 + i][1];
          const int out = std::max({sx - (width - 1), -1 - sx, sy - (height - 1), -1 - sy});
          far = std::min(far, out);
        }
        plan.offsetLimits[chunkIndex].margin = static_cast<std::int16_t>(far);
        chunk.kind = ChunkKind::kZero;
        ++plan.zeroChunks;
        continue;
      }
      if (!anyInside || maxY - minY > 1 || maxX - minX > maxLx) {
        chunk.kind = ChunkKind::kSlow;
        ++plan.slowChunks;
        continue;
      }
      chunk.kind = ChunkKind::kFast;
      chunk.srcX = minX;
      chunk.srcY = minY;
      chunk.rows = static_cast<std::uint8_t>(maxY > minY ? 3 : 2);
      chunk.fixupMask = fixup;
      ++plan.fastChunks;
      plan.fixupPixels += static_cast<std::size_t>(__builtin_popcount(fixup));
      int margin = INT16_MAX;
      int edgeFx = -1, downFy = -1;
      for (int i = 0; i < chunkPx; ++i) {
        const int sx = pxy[x0 + i][0];
        const int sy = pxy[x0 + i][1];
        if (!(sx >= 0 && sx + 1 < width && sy >= 0 && sy + 1 < height)) {
          margin = -1;  // a border or zero pixel: an offset takes the scalar path
          continue;     // stays zero
        }
        const int lx = sx - plan.blockPx * (i / plan.blockPx) - minX;
        margin = std::min({margin, sx, width - 2 - sx, sy, height - 2 - sy});
        if (lx == maxLx) edgeFx = std::max(edgeFx, static_cast<int>(pf[x0 + i] & 31u));
        if (sy > minY) downFy = std::max(downFy, static_cast<int>((pf[x0 + i] >> 5) & 31u));
        codes[i] =
            static_cast<std::uint16_t>(pf[x0 + i] | (sy > minY ? kDyBit : 0) | (lx << kLxShift));
      }
      OffsetLimits& limits = plan.offsetLimits[chunkIndex];
      limits.margin = static_cast<std::int16_t>(margin);
      limits.xCarryLimit = static_cast<std::uint8_t>(edgeFx < 0 ? 32 : 32 - edgeFx);
      limits.yCarryLimit = static_cast<std::uint8_t>(downFy < 0 ? 32 : 32 - downFy);
    }
  }
  return plan;
}

}  // namespace alignd
