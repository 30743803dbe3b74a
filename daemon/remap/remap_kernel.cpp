// Highway compiles this file once per SIMD target (foreach_target) and picks
// the best one at run time (HWY_DYNAMIC_DISPATCH).
#include "daemon/remap/remap_kernel.h"

#include <algorithm>
#include <cstdint>
#include <cstdlib>
#include <cstring>

#undef HWY_TARGET_INCLUDE
#define HWY_TARGET_INCLUDE "daemon/remap/remap_kernel.cpp"
#include <hwy/foreach_target.h>  // IWYU pragma: keep
#include <hwy/highway.h>

HWY_BEFORE_NAMESPACE();
namespace alignd {
namespace HWY_NAMESPACE {
namespace hn = hwy::HWY_NAMESPACE;

template <typename T>
HWY_INLINE void scalarPixels(const RemapPlan& plan, const cv::Mat& src, T* out, int y, int x0,
                             int x1) {
  const cv::Vec2s* xy = plan.xy.ptr<cv::Vec2s>(y);
  const std::uint16_t* f = plan.fraction.ptr<std::uint16_t>(y);
  for (int x = x0; x < x1; ++x) {
    out[x] = remapPixelScalar<T>(src.data, src.step[0], src.cols, src.rows, xy[x][0], xy[x][1],
                                 f[x], plan.floatSum);
  }
}

#if HWY_TARGET != HWY_SCALAR

// Loads the windows of the blocks of one vector: block k of the vector gets
// the 16 bytes at p + 8 * k (one load, then a 64-bit lane permute).
template <class D8, class Idx>
HWY_INLINE hn::Vec<D8> loadWindows(D8 d8, const std::uint8_t* p, const Idx& perm) {
  const hn::Repartition<std::uint64_t, D8> d64;
  const auto v = hn::LoadU(d8, p);
  if (hn::Lanes(d8) <= 16) return v;
  return hn::BitCast(d8, hn::TableLookupLanes(hn::BitCast(d64, v), perm));
}

alignas(64) constexpr std::uint64_t kWindowPerm[8] = {0, 1, 1, 2, 2, 3, 3, 4};

using D8 = hn::CappedTag<std::uint8_t, RemapPlan::kMaxReadBytes>;

// One chunk of an 8-bit image: 16-bit lanes, 8 output pixels per block.
// kOffset: every pixel's fraction moves by (fxo, fyo) 1/32 px (the window
// already moved by the whole pixels), carrying into its window column and
// source row; the caller checked that no carry leaves the window (see
// RemapPlan::OffsetLimits).
template <bool kOffset>
HWY_INLINE void fastChunk8(const std::uint8_t* win, std::size_t step, bool threeRows,
                           const std::uint16_t* codes, std::uint8_t* out, int fxo = 0,
                           int fyo = 0) {
  const D8 d8;
  const hn::Repartition<std::uint16_t, D8> du;
  const hn::Repartition<std::int16_t, D8> di;
  const hn::Repartition<std::uint64_t, D8> d64;
  const hn::Rebind<std::uint8_t, decltype(di)> dout;
  const auto perm = hn::SetTableIndices(d64, kWindowPerm);
  const std::size_t lanes = hn::Lanes(du);
  const std::size_t blocksPerVec = hn::Lanes(d8) / 16;
  const std::size_t vecs = RemapPlan::kBlocksPerChunk / blocksPerVec;

  const auto k31 = hn::Set(di, 31);
  for (std::size_t v = 0; v < vecs; ++v) {
    const std::uint8_t* p = win + v * blocksPerVec * RemapPlan::kBlockStrideBytes;
    const auto c = hn::LoadU(du, codes + v * lanes);
    const auto ci = hn::BitCast(di, c);
    auto fx = hn::And(ci, k31);
    auto fy = hn::And(hn::ShiftRight<5>(ci), k31);
    // Shuffle index per 16-bit lane: low byte = window column (or 0x80 for a
    // zero pixel), high byte 0x80 so the lane's upper byte reads as 0.
    auto lx = hn::And(hn::ShiftRight<RemapPlan::kLxShift>(c), hn::Set(du, 15));
    [[maybe_unused]] auto downBit = hn::And(hn::ShiftRight<10>(c), hn::Set(du, 1));
    if constexpr (kOffset) {
      const auto sx = hn::Add(fx, hn::Set(di, static_cast<std::int16_t>(fxo)));
      const auto sy = hn::Add(fy, hn::Set(di, static_cast<std::int16_t>(fyo)));
      fx = hn::And(sx, k31);
      fy = hn::And(sy, k31);
      lx = hn::Add(lx, hn::BitCast(du, hn::ShiftRight<5>(sx)));
      downBit = hn::Add(downBit, hn::BitCast(du, hn::ShiftRight<5>(sy)));
    }
    const auto z = hn::And(hn::ShiftRight<8>(c), hn::Set(du, 0x80));
    const auto ia = hn::Or(hn::Or(lx, z), hn::Set(du, 0x8000));
    const auto ib = hn::Add(ia, hn::Set(du, 1));
    const auto ia8 = hn::BitCast(d8, ia);
    const auto ib8 = hn::BitCast(d8, ib);

    const auto r0 = loadWindows(d8, p, perm);
    const auto r1 = loadWindows(d8, p + step, perm);
    auto t0 = hn::BitCast(di, hn::TableLookupBytesOr0(r0, ia8));
    auto t1 = hn::BitCast(di, hn::TableLookupBytesOr0(r0, ib8));
    auto b0 = hn::BitCast(di, hn::TableLookupBytesOr0(r1, ia8));
    auto b1 = hn::BitCast(di, hn::TableLookupBytesOr0(r1, ib8));
    if (threeRows) {
      const auto r2 = loadWindows(d8, p + 2 * step, perm);
      const auto c0 = hn::BitCast(di, hn::TableLookupBytesOr0(r2, ia8));
      const auto c1 = hn::BitCast(di, hn::TableLookupBytesOr0(r2, ib8));
      const auto down = kOffset
                            ? hn::RebindMask(di, hn::Ne(downBit, hn::Zero(du)))
                            : hn::RebindMask(di, hn::TestBit(c, hn::Set(du, RemapPlan::kDyBit)));
      t0 = hn::IfThenElse(down, b0, t0);
      t1 = hn::IfThenElse(down, b1, t1);
      b0 = hn::IfThenElse(down, c0, b0);
      b1 = hn::IfThenElse(down, c1, b1);
    }
    // Horizontal: h = (32 - fx) p0 + fx p1, at most 8160: exact in 16 bits.
    const auto hTop = hn::Add(hn::ShiftLeft<5>(t0), hn::Mul(fx, hn::Sub(t1, t0)));
    const auto hBot = hn::Add(hn::ShiftLeft<5>(b0), hn::Mul(fx, hn::Sub(b1, b0)));
    // Vertical: (S + 512) >> 10 with S = 32 hTop + fy (hBot - hTop) needs 18
    // bits; split hTop = 32a + b and d = 32dh + dl so every term fits 16 bits:
    // result = a + ((b + fy dh + ((fy dl + 512) >> 5)) >> 5), exact.
    const auto a = hn::ShiftRight<5>(hTop);
    const auto b = hn::And(hTop, k31);
    const auto d = hn::Sub(hBot, hTop);
    const auto dh = hn::ShiftRight<5>(d);  // arithmetic
    const auto dl = hn::And(d, k31);
    const auto u = hn::Add(b, hn::Mul(fy, dh));
    const auto q = hn::Add(hn::Mul(fy, dl), hn::Set(di, 512));
    const auto r = hn::Add(a, hn::ShiftRight<5>(hn::Add(u, hn::ShiftRight<5>(q))));
    hn::StoreU(hn::DemoteTo(dout, r), dout, out + v * lanes);
  }
}

// Whether this target can sum 16-bit pixels as cv::remap does: a fused sum
// needs a real FMA (Highway emulates MulAdd with two roundings elsewhere).
HWY_INLINE bool simdFloatSum(FloatSum sum) {
  return sum == FloatSum::kSeparate || HWY_NATIVE_FMA;
}

// One chunk of a 16-bit image: 32-bit lanes, 4 output pixels per block.
// kOffset: as fastChunk8.
template <bool kOffset>
HWY_INLINE void fastChunk16(const std::uint8_t* win, std::size_t step, bool threeRows, FloatSum sum,
                            const std::uint16_t* codes, std::uint16_t* out, int fxo = 0,
                            int fyo = 0) {
  const D8 d8;
  const hn::Repartition<std::uint32_t, D8> du;
  const hn::Repartition<std::int32_t, D8> di;
  const hn::Repartition<std::uint64_t, D8> d64;
  const hn::Rebind<std::uint16_t, decltype(du)> dcode;
  const hn::Rebind<std::uint16_t, decltype(di)> dout;
  const auto perm = hn::SetTableIndices(d64, kWindowPerm);
  const std::size_t lanes = hn::Lanes(du);
  const std::size_t blocksPerVec = hn::Lanes(d8) / 16;
  const std::size_t vecs = RemapPlan::kBlocksPerChunk / blocksPerVec;

  const hn::Repartition<float, D8> df;
  const auto k31 = hn::Set(di, 31);
  const auto kInv32 = hn::Set(df, 1.0f / 32.0f);
  const auto kOne = hn::Set(df, 1.0f);
  for (std::size_t v = 0; v < vecs; ++v) {
    const std::uint8_t* p = win + v * blocksPerVec * RemapPlan::kBlockStrideBytes;
    const auto c = hn::PromoteTo(du, hn::LoadU(dcode, codes + v * lanes));
    const auto ci = hn::BitCast(di, c);
    auto fx = hn::And(ci, k31);
    auto fy = hn::And(hn::ShiftRight<5>(ci), k31);
    auto lx = hn::And(hn::ShiftRight<RemapPlan::kLxShift>(c), hn::Set(du, 15));
    [[maybe_unused]] auto downBit = hn::And(hn::ShiftRight<10>(c), hn::Set(du, 1));
    if constexpr (kOffset) {
      const auto sx = hn::Add(fx, hn::Set(di, fxo));
      const auto sy = hn::Add(fy, hn::Set(di, fyo));
      fx = hn::And(sx, k31);
      fy = hn::And(sy, k31);
      lx = hn::Add(lx, hn::BitCast(du, hn::ShiftRight<5>(sx)));
      downBit = hn::Add(downBit, hn::BitCast(du, hn::ShiftRight<5>(sy)));
    }
    // Shuffle index per 32-bit lane: bytes [2lx, 2lx + 1, 0x80, 0x80]
    // (0x80 | ... for a zero pixel): one little-endian 16-bit pixel, zero-extended.
    const auto lx2 = hn::ShiftLeft<1>(lx);
    const auto lo = hn::Or(lx2, hn::And(hn::ShiftRight<8>(c), hn::Set(du, 0x80)));
    const auto ia =
        hn::Or(hn::Or(lo, hn::ShiftLeft<8>(hn::Add(lo, hn::Set(du, 1)))), hn::Set(du, 0x80800000u));
    const auto ib = hn::Add(ia, hn::Set(du, 0x0202));
    const auto ia8 = hn::BitCast(d8, ia);
    const auto ib8 = hn::BitCast(d8, ib);

    const auto r0 = loadWindows(d8, p, perm);
    const auto r1 = loadWindows(d8, p + step, perm);
    auto t0 = hn::BitCast(di, hn::TableLookupBytesOr0(r0, ia8));
    auto t1 = hn::BitCast(di, hn::TableLookupBytesOr0(r0, ib8));
    auto b0 = hn::BitCast(di, hn::TableLookupBytesOr0(r1, ia8));
    auto b1 = hn::BitCast(di, hn::TableLookupBytesOr0(r1, ib8));
    if (threeRows) {
      const auto r2 = loadWindows(d8, p + 2 * step, perm);
      const auto c0 = hn::BitCast(di, hn::TableLookupBytesOr0(r2, ia8));
      const auto c1 = hn::BitCast(di, hn::TableLookupBytesOr0(r2, ib8));
      const auto down = kOffset
                            ? hn::RebindMask(di, hn::Ne(downBit, hn::Zero(du)))
                            : hn::RebindMask(di, hn::TestBit(c, hn::Set(du, RemapPlan::kDyBit)));
      t0 = hn::IfThenElse(down, b0, t0);
      t1 = hn::IfThenElse(down, b1, t1);
      b0 = hn::IfThenElse(down, c0, b0);
      b1 = hn::IfThenElse(down, c1, b1);
    }
    // cv::remap's float path (see remap_plan.h): exact float weights, the
    // four products summed left to right (fused or not, as cv::remap does),
    // rounded half to even.
    const auto fxf = hn::Mul(hn::ConvertTo(df, fx), kInv32);
    const auto fyf = hn::Mul(hn::ConvertTo(df, fy), kInv32);
    const auto gxf = hn::Sub(kOne, fxf);
    const auto gyf = hn::Sub(kOne, fyf);
    const auto w00 = hn::Mul(gyf, gxf), w01 = hn::Mul(gyf, fxf);
    const auto w10 = hn::Mul(fyf, gxf), w11 = hn::Mul(fyf, fxf);
    const auto p00 = hn::ConvertTo(df, t0), p01 = hn::ConvertTo(df, t1);
    const auto p10 = hn::ConvertTo(df, b0), p11 = hn::ConvertTo(df, b1);
    auto t = hn::Mul(p01, w01);
    if (sum == FloatSum::kFused) {
      t = hn::MulAdd(p11, w11, hn::MulAdd(p10, w10, hn::MulAdd(p00, w00, t)));
    } else {
      t = hn::Add(hn::Mul(p00, w00), t);
      t = hn::Add(t, hn::Mul(p10, w10));
      t = hn::Add(t, hn::Mul(p11, w11));
    }
    const auto r = hn::NearestInt(t);
    hn::StoreU(hn::DemoteTo(dout, r), dout, out + v * lanes);
  }
}

// Whether every byte a chunk's window loads lies inside src's buffer. The
// loaded bytes past the pixels a chunk uses may belong to neighbouring rows or
// padding; only leaving the buffer would be wrong.
HWY_INLINE bool windowInBuffer(const cv::Mat& src, std::intptr_t first, int rows) {
  const std::intptr_t begin = reinterpret_cast<std::intptr_t>(src.datastart);
  const std::intptr_t end = reinterpret_cast<std::intptr_t>(src.dataend);
  const std::intptr_t last =
      first + static_cast<std::intptr_t>(rows - 1) * static_cast<std::intptr_t>(src.step[0]) +
      RemapPlan::kMaxReadBytes;
  return first >= begin && last <= end;
}

#endif  // HWY_TARGET != HWY_SCALAR

// A rectification map walks each output row along a slanted source line, so
// the source is read a short run per row: the hardware prefetchers miss those
// runs and every new source line was a demand miss once the image no longer
// fits the cache (16-bit 2048x2048: 12.9 ms per image without this, 3.7 ms with
// it, bench_align BM_Remap). Each chunk therefore asks for the source line of
// the same chunk kPrefetchRows output rows further down (2 to 16 measured
// alike). A prefetch is only a hint; the address is kept inside the image.
constexpr int kPrefetchRows = 8;

template <typename T>
HWY_INLINE void prefetchSource(const RemapPlan& plan, const cv::Mat& src, std::size_t rowChunk,
                               int ahead) {
  const RemapPlan::Chunk& next = plan.chunks[rowChunk + static_cast<std::size_t>(ahead)];
  const std::intptr_t sy = std::clamp(next.srcY + 1, 0, src.rows - 1);
  const std::intptr_t sx = std::clamp(next.srcX, 0, src.cols - 1);
  __builtin_prefetch(src.data + sy * static_cast<std::intptr_t>(src.step[0]) +
                     sx * static_cast<std::intptr_t>(sizeof(T)));
}

template <typename T>
void remapRowsT(const RemapPlan& plan, const cv::Mat& src, cv::Mat& dst, int y0, int y1) {
  const int chunkPx = plan.chunkPx;
  const int cpr = plan.chunksPerRow;
  const int width = plan.outputSize.width;
  for (int y = y0; y < y1; ++y) {
    T* out = dst.ptr<T>(y);
    const std::size_t rowChunk = static_cast<std::size_t>(y) * static_cast<std::size_t>(cpr);
    for (int c = 0; c < cpr; ++c) {
      const RemapPlan::Chunk& chunk = plan.chunks[rowChunk + static_cast<std::size_t>(c)];
      if (y + kPrefetchRows < y1) prefetchSource<T>(plan, src, rowChunk, kPrefetchRows * cpr + c);
      const int x0 = c * chunkPx;
      T* o = out + x0;
      if (chunk.kind == RemapPlan::ChunkKind::kZero) {
        std::memset(o, 0, sizeof(T) * static_cast<std::size_t>(chunkPx));
        continue;
      }
#if HWY_TARGET != HWY_SCALAR
      if (chunk.kind == RemapPlan::ChunkKind::kFast &&
          (sizeof(T) == 1 || simdFloatSum(plan.floatSum))) {
        const std::intptr_t first =
            reinterpret_cast<std::intptr_t>(src.data) +
            static_cast<std::intptr_t>(chunk.srcY) * static_cast<std::intptr_t>(src.step[0]) +
            static_cast<std::intptr_t>(chunk.srcX) * static_cast<std::intptr_t>(sizeof(T));
        if (windowInBuffer(src, first, chunk.rows)) {
          const std::uint16_t* codes =
              plan.codes.data() +
              (rowChunk + static_cast<std::size_t>(c)) * static_cast<std::size_t>(chunkPx);
          const auto* win = reinterpret_cast<const std::uint8_t*>(first);
          if constexpr (sizeof(T) == 1) {
            fastChunk8<false>(win, src.step[0], chunk.rows == 3, codes, o);
          } else {
            fastChunk16<false>(win, src.step[0], chunk.rows == 3, plan.floatSum, codes, o);
          }
          for (std::uint32_t m = chunk.fixupMask; m != 0; m &= m - 1) {
            const int i = __builtin_ctz(m);
            scalarPixels<T>(plan, src, out, y, x0 + i, x0 + i + 1);
          }
          continue;
        }
      }
#endif
      scalarPixels<T>(plan, src, out, y, x0, x0 + chunkPx);
    }
    scalarPixels<T>(plan, src, out, y, cpr * chunkPx, width);  // the row's tail
  }
}

// One output pixel with its source moved by `s` (1/32 px), exactly as
// cv::remap computes it on the shifted map (remap_offset.h).
template <typename T>
HWY_INLINE T shiftedPixel(const RemapPlan& plan, const cv::Mat& src, const cv::Vec2s& xy,
                          std::uint16_t f, Shift32 s) {
  const std::int64_t px = std::int64_t{xy[0]} * 32 + (f & 31u) + s.x;
  const std::int64_t py = std::int64_t{xy[1]} * 32 + ((f >> 5) & 31u) + s.y;
  const int sx = static_cast<int>(std::clamp<std::int64_t>(px >> 5, -32768, 32767));
  const int sy = static_cast<int>(std::clamp<std::int64_t>(py >> 5, -32768, 32767));
  const unsigned index = static_cast<unsigned>(((py & 31) << 5) | (px & 31));
  return remapPixelScalar<T>(src.data, src.step[0], src.cols, src.rows, sx, sy, index,
                             plan.floatSum);
}

template <typename T>
HWY_INLINE void shiftedPixels(const RemapPlan& plan, const cv::Mat& src, T* out, int y, int x0,
                              int x1, Shift32 s) {
  const cv::Vec2s* xy = plan.xy.ptr<cv::Vec2s>(y);
  const std::uint16_t* f = plan.fraction.ptr<std::uint16_t>(y);
  for (int x = x0; x < x1; ++x) out[x] = shiftedPixel<T>(plan, src, xy[x], f[x], s);
}

// The rows with a disparity offset: every block's shift (remap_offset.h), then
// per chunk the window path when the chunk's limits allow the shift (the
// window moved by the whole pixels, the fractions carried in the lanes), the
// zero fill when the chunk stays outside, else the scalar path on the shifted
// positions.
template <typename T>
void remapRowsShiftedT(const RemapPlan& plan, const cv::Mat& src, cv::Mat& dst, int y0, int y1,
                       const DisparityOffset& offset) {
  const int chunkPx = plan.chunkPx;
  const int cpr = plan.chunksPerRow;
  const int width = plan.outputSize.width;
  for (int y = y0; y < y1; ++y) {
    T* out = dst.ptr<T>(y);
    const cv::Vec2f* dd = plan.dSrcDd.ptr<cv::Vec2f>(y);
    const std::size_t rowChunk = static_cast<std::size_t>(y) * static_cast<std::size_t>(cpr);
    int block = -1;
    Shift32 s;
    for (int c = 0; c < cpr; ++c) {
      const int x0 = c * chunkPx;
      if (x0 / kOffsetBlockPx != block) {
        block = x0 / kOffsetBlockPx;
        s = shift32(offset, dd[block], block, y, width);
      }
      const std::size_t index = rowChunk + static_cast<std::size_t>(c);
      const RemapPlan::Chunk& chunk = plan.chunks[index];
      const RemapPlan::OffsetLimits& limits = plan.offsetLimits[index];
      if (y + kPrefetchRows < y1) prefetchSource<T>(plan, src, rowChunk, kPrefetchRows * cpr + c);
      T* o = out + x0;
      [[maybe_unused]] const int ix = s.x >> 5, iy = s.y >> 5;  // floor
      [[maybe_unused]] const int fxo = s.x & 31, fyo = s.y & 31;
      const int whole = std::max(std::abs(ix), std::abs(iy));
      if (chunk.kind == RemapPlan::ChunkKind::kZero && whole + 2 <= limits.margin) {
        std::memset(o, 0, sizeof(T) * static_cast<std::size_t>(chunkPx));
        continue;
      }
#if HWY_TARGET != HWY_SCALAR
      if (chunk.kind == RemapPlan::ChunkKind::kFast && whole + 1 <= limits.margin &&
          fxo < limits.xCarryLimit && fyo < limits.yCarryLimit &&
          (sizeof(T) == 1 || simdFloatSum(plan.floatSum))) {
        const int rows = chunk.rows == 3 || fyo > 0 ? 3 : 2;
        const std::intptr_t first =
            reinterpret_cast<std::intptr_t>(src.data) +
            static_cast<std::intptr_t>(chunk.srcY + iy) * static_cast<std::intptr_t>(src.step[0]) +
            static_cast<std::intptr_t>(chunk.srcX + ix) * static_cast<std::intptr_t>(sizeof(T));
        if (windowInBuffer(src, first, rows)) {
          const std::uint16_t* codes =
              plan.codes.data() + index * static_cast<std::size_t>(chunkPx);
          const auto* win = reinterpret_cast<const std::uint8_t*>(first);
          if constexpr (sizeof(T) == 1) {
            fastChunk8<true>(win, src.step[0], rows == 3, codes, o, fxo, fyo);
          } else {
            fastChunk16<true>(win, src.step[0], rows == 3, plan.floatSum, codes, o, fxo, fyo);
          }
          continue;
        }
      }
#endif
      shiftedPixels<T>(plan, src, out, y, x0, x0 + chunkPx, s);
    }
    for (int x = cpr * chunkPx; x < width; ++x) {  // the row's tail
      const int b = x / kOffsetBlockPx;
      shiftedPixels<T>(plan, src, out, y, x, x + 1, shift32(offset, dd[b], b, y, width));
    }
  }
}

void RemapRows(const RemapPlan& plan, const cv::Mat& src, cv::Mat& dst, int y0, int y1,
               const DisparityOffset* offset) {
  if (offset != nullptr && !offset->isZero() && !plan.dSrcDd.empty()) {
    if (plan.elemSize == 1) {
      remapRowsShiftedT<std::uint8_t>(plan, src, dst, y0, y1, *offset);
    } else {
      remapRowsShiftedT<std::uint16_t>(plan, src, dst, y0, y1, *offset);
    }
    return;
  }
  if (plan.elemSize == 1) {
    remapRowsT<std::uint8_t>(plan, src, dst, y0, y1);
  } else {
    remapRowsT<std::uint16_t>(plan, src, dst, y0, y1);
  }
}

const char* TargetName() {
  return hwy::TargetName(HWY_TARGET);
}

}  // namespace HWY_NAMESPACE
}  // namespace alignd
HWY_AFTER_NAMESPACE();

#if HWY_ONCE
namespace alignd {

HWY_EXPORT(RemapRows);
HWY_EXPORT(TargetName);

void remapRows(const RemapPlan& plan, const cv::Mat& src, cv::Mat& dst, int y0, int y1,
               const DisparityOffset* offset) {
  HWY_DYNAMIC_DISPATCH(RemapRows)(plan, src, dst, y0, y1, offset);
}

const char* remapKernelTarget() {
  return HWY_DYNAMIC_DISPATCH(TargetName)();
}

}  // namespace alignd
#endif  // HWY_ONCE
