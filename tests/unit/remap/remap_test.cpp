// The fast remap kernel against cv::remap on the same fixed-point map: rectification
// maps of a plausible camera and hostile random maps, 8-bit and 16-bit, odd sizes.
#include <cstdint>
#include <iostream>
#include <memory>
#include <random>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <hwy/targets.h>
#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "daemon/align/rig_aligner.h"
#include "daemon/remap/fast_remapper.h"
#include "daemon/remap/opencv_remapper.h"
#include "daemon/remap/remapper.h"
#include "tests/unit/remap/test_maps.h"
#include "tools/simulate/reference_rig.h"

namespace alignd {
namespace {

using test::Maps;
using test::randomMaps;
using test::rectificationMaps;

// A smooth ramp map (scale, rotation and offset), crossing every image edge.
Maps affineMaps(cv::Size out, double scale, double angleDeg, cv::Point2d offset) {
  const double c = std::cos(angleDeg * CV_PI / 180.0) * scale;
  const double s = std::sin(angleDeg * CV_PI / 180.0) * scale;
  cv::Mat fx(out, CV_32FC1), fy(out, CV_32FC1);
  for (int y = 0; y < out.height; ++y) {
    for (int x = 0; x < out.width; ++x) {
      fx.at<float>(y, x) = static_cast<float>(c * x - s * y + offset.x);
      fy.at<float>(y, x) = static_cast<float>(s * x + c * y + offset.y);
    }
  }
  Maps m;
  cv::convertMaps(fx, fy, m.xy, m.fraction, CV_16SC2);
  return m;
}

cv::Mat texture(cv::Size size, int type, std::uint32_t seed) {
  cv::Mat img(size, type);
  cv::RNG rng(seed);
  const double top = type == CV_8UC1 ? 256.0 : 65536.0;
  rng.fill(img, cv::RNG::UNIFORM, 0.0, top);
  return img;
}

struct Comparison {
  double maxDiff = 0;
  double differingFraction = 0;
  int zeroBorderMismatches = 0;  // cv::remap gave 0 for a pixel outside, fast did not
};

Comparison compareWithOpenCv(const Maps& maps, const cv::Mat& src, const std::string& what) {
  RemapSpec spec{maps.xy, maps.fraction, src.size(), src.type(), {}};
  auto fast = makeRemapper("fast", spec);
  auto ref = makeRemapper("opencv", spec);
  EXPECT_TRUE(fast.isOk()) << fast.message();
  EXPECT_TRUE(ref.isOk()) << ref.message();
  cv::Mat want(maps.xy.size(), src.type(), cv::Scalar(77));
  cv::Mat got(maps.xy.size(), src.type(), cv::Scalar(99));
  EXPECT_TRUE(ref.value()->remap(src, want).isOk());
  const Status s = fast.value()->remap(src, got);
  EXPECT_TRUE(s.isOk()) << s.message();

  Comparison c;
  cv::Mat diff;
  cv::absdiff(want, got, diff);
  cv::minMaxLoc(diff, nullptr, &c.maxDiff);
  c.differingFraction =
      static_cast<double>(cv::countNonZero(diff)) / static_cast<double>(diff.total());
  // Pixels whose four taps are all outside the source must be 0 in both.
  for (int y = 0; y < maps.xy.rows; ++y) {
    for (int x = 0; x < maps.xy.cols; ++x) {
      const cv::Vec2s p = maps.xy.at<cv::Vec2s>(y, x);
      const bool outside = p[0] >= src.cols || p[0] + 1 < 0 || p[1] >= src.rows || p[1] + 1 < 0;
      if (!outside) continue;
      const double w =
          src.depth() == CV_8U ? want.at<std::uint8_t>(y, x) : want.at<std::uint16_t>(y, x);
      const double g =
          src.depth() == CV_8U ? got.at<std::uint8_t>(y, x) : got.at<std::uint16_t>(y, x);
      if (w == 0 && g != 0) ++c.zeroBorderMismatches;
    }
  }
  const auto& plan = dynamic_cast<const FastRemapper&>(*fast.value()).plan();
  std::cout << "[ remap    ] " << what << " (" << FastRemapper::simdTarget()
            << "): max |fast - cv::remap| = " << c.maxDiff
            << ", pixels differing = " << c.differingFraction * 100.0 << " %"
            << ", chunks fast/zero/slow = " << plan.fastChunks << "/" << plan.zeroChunks << "/"
            << plan.slowChunks << ", fixup pixels = " << plan.fixupPixels << "\n";
  return c;
}

void expectExact(const Comparison& c) {
  EXPECT_EQ(c.maxDiff, 0.0);
  EXPECT_EQ(c.differingFraction, 0.0);
  EXPECT_EQ(c.zeroBorderMismatches, 0);
}

class RemapDepth : public ::testing::TestWithParam<int> {};

TEST_P(RemapDepth, RectificationMapMatchesOpenCv) {
  const int type = GetParam();
  const cv::Size size(1280, 1024);
  const cv::Mat src = texture(size, type, 1);
  // Reference camera (no shift) and a shifted camera (a band of zero border).
  expectExact(compareWithOpenCv(rectificationMaps(size, 0.0), src, "rectify 1280x1024"));
  expectExact(compareWithOpenCv(rectificationMaps(size, 23.7), src, "rectify+shift 23.7 px"));
  expectExact(
      compareWithOpenCv(rectificationMaps(size, -61.2, -1.5), src, "rectify+shift -61.2 px"));
}

TEST_P(RemapDepth, RectificationMapUsesTheFastPath) {
  const cv::Size size(1280, 1024);
  RemapSpec spec;
  const Maps m = rectificationMaps(size, 23.7);
  spec = {m.xy, m.fraction, size, GetParam(), {}};
  const FastRemapper fast(spec);
  // Not a speed test: a rectification map must not fall back to scalar code
  // for more than a sliver of its chunks, or the kernel's design has failed.
  const auto& plan = fast.plan();
  const double slow = static_cast<double>(plan.slowChunks) /
                      static_cast<double>(plan.fastChunks + plan.slowChunks + plan.zeroChunks);
  EXPECT_LT(slow, 0.02) << "slow " << plan.slowChunks << " fast " << plan.fastChunks;
}

TEST_P(RemapDepth, OddSizesMatchOpenCv) {
  const int type = GetParam();
  const cv::Size srcSize(641, 479);
  const cv::Mat src = texture(srcSize, type, 2);
  for (const cv::Size out : {cv::Size(641, 479), cv::Size(1001, 77), cv::Size(7, 5),
                             cv::Size(33, 3), cv::Size(95, 200)}) {
    expectExact(
        compareWithOpenCv(rectificationMaps(out, 4.25), src,
                          "odd " + std::to_string(out.width) + "x" + std::to_string(out.height)));
  }
}

TEST_P(RemapDepth, RandomMapsWithOutsideCoordinatesMatchOpenCv) {
  const int type = GetParam();
  const cv::Mat src = texture(cv::Size(331, 257), type, 3);
  for (std::uint32_t seed = 10; seed < 14; ++seed) {
    expectExact(compareWithOpenCv(randomMaps(cv::Size(203 + seed, 61), src.size(), seed), src,
                                  "random seed " + std::to_string(seed)));
  }
}

TEST_P(RemapDepth, AffineMapsAcrossEveryEdgeMatchOpenCv) {
  const int type = GetParam();
  const cv::Mat src = texture(cv::Size(300, 211), type, 4);
  // Scale near 1 (fast path) and far from it (scalar path), rotations that step
  // across source rows, offsets that push every edge in and out of view.
  expectExact(compareWithOpenCv(affineMaps(cv::Size(333, 250), 1.0, 2.0, {-15.3, -9.7}), src,
                                "affine 1.0 2deg"));
  expectExact(compareWithOpenCv(affineMaps(cv::Size(333, 250), 0.97, -4.0, {-5.1, 20.4}), src,
                                "affine 0.97 -4deg"));
  expectExact(compareWithOpenCv(affineMaps(cv::Size(333, 250), 1.6, 30.0, {40.0, -60.0}), src,
                                "affine 1.6 30deg"));
  expectExact(compareWithOpenCv(affineMaps(cv::Size(333, 250), 1.0, 0.0, {-0.5, -0.5}), src,
                                "affine half px"));
  expectExact(
      compareWithOpenCv(affineMaps(cv::Size(333, 250), 1.0, 0.0, {0.0, 0.0}), src, "identity"));
}

TEST_P(RemapDepth, RoiSourceAndDestinationMatchOpenCv) {
  const int type = GetParam();
  // A source that is a view into a larger buffer (non-continuous rows) and a
  // destination view: the kernel must use the views' steps, and may not read
  // outside the parent buffer even at the view's last row.
  const cv::Mat parent = texture(cv::Size(700, 520), type, 5);
  const cv::Mat src = parent(cv::Rect(30, 17, 640, 480));
  const Maps m = rectificationMaps(cv::Size(640, 480), -12.5, 1.0);
  RemapSpec spec{m.xy, m.fraction, src.size(), type, {}};
  auto fast = makeRemapper("fast", spec);
  ASSERT_TRUE(fast.isOk());
  cv::Mat dstParent(500, 660, type, cv::Scalar(5));
  cv::Mat dst = dstParent(cv::Rect(9, 11, 640, 480));
  ASSERT_TRUE(fast.value()->remap(src, dst).isOk());
  cv::Mat want;
  cv::remap(src, want, m.xy, m.fraction, cv::INTER_LINEAR, cv::BORDER_CONSTANT, 0);
  EXPECT_EQ(cv::norm(want, dst, cv::NORM_INF), 0.0);
  // Pixels of the destination parent outside the view are untouched.
  EXPECT_EQ(cv::countNonZero(dstParent.row(0) != 5), 0);
}

TEST_P(RemapDepth, ThreadCountDoesNotChangeTheResult) {
  const int type = GetParam();
  const cv::Size size(1280, 1024);
  const cv::Mat src = texture(size, type, 6);
  const Maps m = rectificationMaps(size, 8.0);
  auto fast = makeRemapper("fast", {m.xy, m.fraction, size, type, {}});
  ASSERT_TRUE(fast.isOk());
  const int saved = cv::getNumThreads();
  cv::Mat one(size, type), many(size, type);
  cv::setNumThreads(1);
  ASSERT_TRUE(fast.value()->remap(src, one).isOk());
  cv::setNumThreads(std::max(4, cv::getNumberOfCPUs()));
  ASSERT_TRUE(fast.value()->remap(src, many).isOk());
  cv::setNumThreads(saved);
  EXPECT_EQ(cv::norm(one, many, cv::NORM_INF), 0.0);
}

INSTANTIATE_TEST_SUITE_P(Depths, RemapDepth, ::testing::Values(CV_8UC1, CV_16UC1),
                         [](const auto& param_info) {
                           return param_info.param == CV_8UC1 ? "u8" : "u16";
                         });

TEST(Remap16, IntegerPositionsGiveTheSourcePixel) {
  // At an integer source position the 16-bit result is the source pixel itself
  // (cv::remap's float weights are {1, 0, 0, 0} there), even with strong contrast.
  cv::Mat src(64, 64, CV_16UC1);
  for (int y = 0; y < 64; ++y) {
    for (int x = 0; x < 64; ++x) src.at<std::uint16_t>(y, x) = ((x + y) % 2) ? 65535 : 20000;
  }
  const Maps m = affineMaps(cv::Size(64, 64), 1.0, 0.0, {0.0, 0.0});
  expectExact(compareWithOpenCv(m, src, "16-bit integer positions"));
  auto fast = makeRemapper("fast", {m.xy, m.fraction, src.size(), CV_16UC1, {}});
  ASSERT_TRUE(fast.isOk());
  cv::Mat got(src.size(), CV_16UC1);
  ASSERT_TRUE(fast.value()->remap(src, got).isOk());
  EXPECT_EQ(cv::norm(got, src, cv::NORM_INF), 0.0);
}

TEST(Remap16, HalfwayValuesRoundHalfToEvenAsOpenCv) {
  // cv::remap computes 16-bit bilinear in float and rounds half to even, so a
  // value exactly between two grey levels goes to the even one: 1.5 -> 2 and
  // 2.5 -> 2 (integer rounding would give 3). Half a pixel to the right of
  // columns holding 1, 2, 3, ...
  cv::Mat src(8, 64, CV_16UC1);
  for (int y = 0; y < 8; ++y) {
    for (int x = 0; x < 64; ++x) src.at<std::uint16_t>(y, x) = static_cast<std::uint16_t>(x + 1);
  }
  const Maps m = affineMaps(cv::Size(62, 6), 1.0, 0.0, {0.5, 0.0});
  expectExact(compareWithOpenCv(m, src, "16-bit half-way values"));
  auto fast = makeRemapper("fast", {m.xy, m.fraction, src.size(), CV_16UC1, {}});
  ASSERT_TRUE(fast.isOk());
  cv::Mat got(m.xy.size(), CV_16UC1);
  ASSERT_TRUE(fast.value()->remap(src, got).isOk());
  for (int x = 0; x < got.cols; ++x) {
    const int lo = x + 1;  // exact value lo + 0.5
    const int even = (lo % 2 == 0) ? lo : lo + 1;
    EXPECT_EQ(got.at<std::uint16_t>(2, x), even) << "x " << x;
  }
}

TEST(RemapTargets, EverySimdTargetBuiltHereMatchesOpenCv) {
  // The payload runs another SIMD target (NEON) than this machine: check each
  // target compiled into the kernel that this CPU can run (AVX-512, AVX2, SSE4,
  // scalar ...), both depths, on a rectification map and a hostile random map.
  const cv::Size size(640, 512);
  const Maps rect = rectificationMaps(size, -17.3, 0.8);
  const Maps random = randomMaps(cv::Size(333, 97), cv::Size(301, 211), 99);
  std::vector<std::string> seen;
  for (const std::int64_t target : hwy::SupportedAndGeneratedTargets()) {
    hwy::SetSupportedTargetsForTest(target);
    const std::string name = std::string(FastRemapper::simdTarget());
    EXPECT_EQ(name, hwy::TargetName(target));
    seen.push_back(name);
    for (const int type : {CV_8UC1, CV_16UC1}) {
      expectExact(compareWithOpenCv(rect, texture(size, type, 7), "target " + name));
      expectExact(
          compareWithOpenCv(random, texture(cv::Size(301, 211), type, 8), "target " + name));
    }
  }
  hwy::SetSupportedTargetsForTest(0);
  std::cout << "[ remap    ] cv::remap's 16-bit sum here: "
            << (openCvFloatSum() == FloatSum::kFused ? "fused (FMA)" : "separate roundings")
            << "\n";
#if HWY_ARCH_X86
  // The x86-64 machines the suite runs on have SSE4 and AVX2 at least.
  EXPECT_GE(seen.size(), 2u) << "only one SIMD target was exercised";
#else
  // A NEON-only arm64 CPU (Cortex-A57/A72, Carmel) has one target; SVE CPUs more.
  EXPECT_GE(seen.size(), 1u) << "no SIMD target was exercised";
#endif
}

TEST(FusedMapRemapper, FastKernelBehindApplyGivesTheSameAlignedImages) {
  // The daemon's hot path, FusedRectifyMap::apply, with each remapper behind it:
  // the reference rig's fused maps at a disparity, both cameras, both depths.
  const cv::Size size(1280, 1024);
  auto aligner = RigAligner::create(sim::referenceRig(size));
  ASSERT_TRUE(aligner.isOk()) << aligner.message();
  for (const int type : {CV_8UC1, CV_16UC1}) {
    auto plain = aligner->buildMaps(31.4);
    auto withFast = aligner->buildMaps(31.4);
    auto withOpenCv = aligner->buildMaps(31.4);
    ASSERT_TRUE(plain && withFast && withOpenCv);
    for (std::size_t c = 0; c < plain->maps.size(); ++c) {
      EXPECT_EQ(plain->maps[c].remapper(), nullptr);
      ASSERT_TRUE(withFast->maps[c].useRemapper("fast", type).isOk());
      ASSERT_TRUE(withOpenCv->maps[c].useRemapper("opencv", type).isOk());
      EXPECT_EQ(withFast->maps[c].remapper()->name(), "fast");
      const cv::Mat src = texture(size, type, 40 + static_cast<std::uint32_t>(c));
      cv::Mat a(size, type), b(size, type, cv::Scalar(1)), o(size, type, cv::Scalar(2));
      ASSERT_TRUE(plain->maps[c].apply(src, a));
      ASSERT_TRUE(withFast->maps[c].apply(src, b));
      ASSERT_TRUE(withOpenCv->maps[c].apply(src, o));
      EXPECT_EQ(cv::norm(a, b, cv::NORM_INF), 0.0) << "camera " << c << " type " << type;
      EXPECT_EQ(cv::norm(a, o, cv::NORM_INF), 0.0) << "camera " << c << " type " << type;
      // A frame of the other depth is refused, not misread.
      const cv::Mat other(size, type == CV_8UC1 ? CV_16UC1 : CV_8UC1, cv::Scalar(9));
      cv::Mat otherDst(size, other.type(), cv::Scalar(4));
      EXPECT_FALSE(withFast->maps[c].apply(other, otherDst));
      EXPECT_EQ(cv::countNonZero(otherDst != 4), 0);
    }
  }
  auto maps = aligner->buildMaps(0.0);
  ASSERT_TRUE(maps);
  const Status bad = maps->maps[0].useRemapper("gpu", CV_8UC1);
  ASSERT_FALSE(bad.isOk());
  EXPECT_NE(bad.message().find("gpu"), std::string::npos);
  EXPECT_EQ(maps->maps[0].remapper(), nullptr);
}

TEST(RemapFactory, RejectsUnknownNamesAndBadMaps) {
  const Maps m = rectificationMaps(cv::Size(64, 48), 0.0);
  auto bad = makeRemapper("cuda", {m.xy, m.fraction, cv::Size(64, 48), CV_8UC1, {}});
  ASSERT_FALSE(bad.isOk());
  EXPECT_NE(bad.message().find("cuda"), std::string::npos);

  cv::Mat floatMap(48, 64, CV_32FC2);
  auto wrongXy = makeRemapper("fast", {floatMap, m.fraction, cv::Size(64, 48), CV_8UC1, {}});
  ASSERT_FALSE(wrongXy.isOk());
  EXPECT_NE(wrongXy.message().find("'xy'"), std::string::npos);

  auto wrongFraction = makeRemapper(
      "fast", {m.xy, m.fraction(cv::Rect(0, 0, 10, 10)), cv::Size(64, 48), CV_8UC1, {}});
  ASSERT_FALSE(wrongFraction.isOk());
  EXPECT_NE(wrongFraction.message().find("'fraction'"), std::string::npos);

  auto wrongType = makeRemapper("opencv", {m.xy, m.fraction, cv::Size(64, 48), CV_32FC1, {}});
  ASSERT_FALSE(wrongType.isOk());
  EXPECT_NE(wrongType.message().find("'sourceType'"), std::string::npos);
}

TEST(RemapFactory, WrongImagesAreErrorsAndLeaveDstUntouched) {
  const Maps m = rectificationMaps(cv::Size(64, 48), 0.0);
  for (const char* name : {"fast", "opencv"}) {
    auto r = makeRemapper(name, {m.xy, m.fraction, cv::Size(64, 48), CV_8UC1, {}});
    ASSERT_TRUE(r.isOk());
    EXPECT_EQ(r.value()->name(), name);
    cv::Mat dst(48, 64, CV_8UC1, cv::Scalar(3));
    const cv::Mat small(40, 64, CV_8UC1, cv::Scalar(1));
    EXPECT_FALSE(r.value()->remap(small, dst).isOk()) << name;
    const cv::Mat wide(48, 64, CV_16UC1, cv::Scalar(1));
    EXPECT_FALSE(r.value()->remap(wide, dst).isOk()) << name;
    const cv::Mat good(48, 64, CV_8UC1, cv::Scalar(1));
    cv::Mat unsized;
    const Status s = r.value()->remap(good, unsized);
    EXPECT_FALSE(s.isOk()) << name;
    EXPECT_NE(s.message().find("pre-sized"), std::string::npos);
    EXPECT_FALSE(r.value()->remap(dst, dst).isOk()) << name;  // in place
    EXPECT_EQ(cv::countNonZero(dst != 3), 0) << name;
  }
}

}  // namespace
}  // namespace alignd
