#include "daemon/align/quality.h"

#include <cmath>
#include <random>

#include <gtest/gtest.h>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

namespace alignd {
namespace {

cv::Mat texture(cv::Size size, int seed) {
  cv::Mat noise(size, CV_32F);
  cv::RNG rng(static_cast<std::uint64_t>(seed));
  rng.fill(noise, cv::RNG::NORMAL, 0.0, 1.0);
  cv::Mat smooth;
  cv::GaussianBlur(noise, smooth, cv::Size(0, 0), 2.0);
  cv::Mat out;
  smooth.convertTo(out, CV_8U, 60.0 / 0.2, 128.0);
  return out;
}

cv::Mat withNoise(const cv::Mat& img, double sigma, int seed) {
  cv::Mat n(img.size(), CV_32F);
  cv::RNG rng(static_cast<std::uint64_t>(seed));
  rng.fill(n, cv::RNG::NORMAL, 0.0, sigma);
  cv::Mat f;
  img.convertTo(f, CV_32F);
  f += n;
  cv::Mat out;
  f.convertTo(out, img.type());
  return out;
}

TEST(Ssim, IdenticalImagesScoreOne) {
  const cv::Mat a = texture({320, 240}, 1);
  EXPECT_NEAR(ssim(a, a), 1.0, 1e-6);
  cv::Mat a16;
  a.convertTo(a16, CV_16U, 257.0);
  EXPECT_NEAR(ssim(a16, a16), 1.0, 1e-6);
}

// Constant images: SSIM reduces to the luminance term (2·ma·mb + C1) /
// (ma² + mb² + C1), the contrast-structure term being C2 / C2.
TEST(Ssim, MatchesTheFormulaOnConstantImages) {
  const cv::Mat a(64, 64, CV_8UC1, cv::Scalar(100));
  const cv::Mat b(64, 64, CV_8UC1, cv::Scalar(140));
  const double c1 = (0.01 * 255) * (0.01 * 255);
  EXPECT_NEAR(ssim(a, b), (2.0 * 100 * 140 + c1) / (100.0 * 100 + 140.0 * 140 + c1), 1e-5);
}

TEST(Ssim, DegradationLowersIt) {
  const cv::Mat a = texture({320, 240}, 2);
  const double light = ssim(a, withNoise(a, 3.0, 5));
  const double heavy = ssim(a, withNoise(a, 15.0, 6));
  cv::Mat blurred;
  cv::GaussianBlur(a, blurred, cv::Size(0, 0), 2.0);
  const double blur = ssim(a, blurred);
  cv::Mat shifted;
  cv::warpAffine(a, shifted, cv::Matx23d(1, 0, 1.5, 0, 1, 0), a.size(), cv::INTER_LINEAR,
                 cv::BORDER_REFLECT);
  const double misaligned = ssim(a, shifted);
  EXPECT_LT(light, 1.0);
  EXPECT_LT(heavy, light);
  EXPECT_LT(blur, 0.95);
  EXPECT_LT(misaligned, 0.9);
  EXPECT_GT(heavy, 0.0);
}

// The masked mean: a mask over everything gives ssim(); over the left half
// of a pair whose right half disagrees it scores the left half alone (the
// windows near the mask's edge still read the right half: kept 20 px off).
TEST(Ssim, MaskedAveragesOverTheMaskOnly) {
  const cv::Mat a = texture({320, 240}, 3);
  cv::Mat b = a.clone();
  withNoise(a, 40.0, 7)(cv::Rect(160, 0, 160, 240)).copyTo(b(cv::Rect(160, 0, 160, 240)));
  const cv::Mat all(a.size(), CV_8UC1, cv::Scalar(255));
  EXPECT_DOUBLE_EQ(ssimMasked(a, b, all), ssim(a, b));

  cv::Mat left(a.size(), CV_8UC1, cv::Scalar(0));
  left(cv::Rect(0, 0, 140, 240)).setTo(255);
  cv::Mat right(a.size(), CV_8UC1, cv::Scalar(0));
  right(cv::Rect(180, 0, 140, 240)).setTo(255);
  EXPECT_NEAR(ssimMasked(a, b, left), 1.0, 1e-6);
  EXPECT_LT(ssimMasked(a, b, right), 0.8);
  EXPECT_LT(ssim(a, b), ssimMasked(a, b, left));
  EXPECT_GT(ssim(a, b), ssimMasked(a, b, right));

  // No pixel counts, or a mask of another size or type: NaN.
  EXPECT_TRUE(std::isnan(ssimMasked(a, b, cv::Mat(a.size(), CV_8UC1, cv::Scalar(0)))));
  EXPECT_TRUE(std::isnan(ssimMasked(a, b, cv::Mat(10, 10, CV_8UC1, cv::Scalar(255)))));
  EXPECT_TRUE(std::isnan(ssimMasked(a, b, cv::Mat(a.size(), CV_32F, cv::Scalar(1)))));
}

TEST(SsimMeter, MeasuresOnlyTheOverlap) {
  const cv::Size size(640, 480);
  const cv::Rect overlap(30, 20, 560, 420);
  const cv::Mat a = texture(size, 3);
  cv::Mat b = withNoise(a, 4.0, 7);
  cv::Mat bBorder = b.clone();
  bBorder.setTo(0);
  b(overlap).copyTo(bBorder(overlap));  // black borders outside the overlap
  QualityOptions o;
  o.downscale = 1;
  Result<SsimMeter> meter = SsimMeter::create(o, size, CV_8UC1);
  ASSERT_TRUE(meter) << meter.message();
  const double inside = meter->measure(a, bBorder, overlap);
  EXPECT_NEAR(inside, ssim(a(overlap), b(overlap)), 1e-6);
  EXPECT_LT(ssim(a, bBorder), inside - 0.05);  // the borders would have cost this much
  // Repeated calls on the same buffers give the same score; a different
  // overlap does not read stale pixels outside it.
  EXPECT_DOUBLE_EQ(meter->measure(a, bBorder, overlap), inside);
  const cv::Rect smaller(100, 100, 200, 150);
  EXPECT_NEAR(meter->measure(a, bBorder, smaller), ssim(a(smaller), b(smaller)), 1e-6);
}

TEST(SsimMeter, DownscaledScoreIsThatOfTheShrunkCopy) {
  const cv::Size size(640, 480);
  const cv::Rect overlap(30, 20, 560, 420);
  const cv::Mat a = texture(size, 4);
  const cv::Mat b = withNoise(a, 6.0, 8);
  QualityOptions o;
  o.downscale = 2;
  Result<SsimMeter> meter = SsimMeter::create(o, size, CV_8UC1);
  ASSERT_TRUE(meter);
  EXPECT_EQ(meter->scale(), 2);
  // The shrunk copy: the exact mean of each 2x2 block (INTER_AREA in float).
  cv::Mat fa, fb, sa, sb;
  a(overlap).convertTo(fa, CV_32F);
  b(overlap).convertTo(fb, CV_32F);
  cv::resize(fa, sa, cv::Size(280, 210), 0, 0, cv::INTER_AREA);
  cv::resize(fb, sb, cv::Size(280, 210), 0, 0, cv::INTER_AREA);
  EXPECT_NEAR(meter->measure(a, b, overlap), ssim(sa, sb, 255.0), 1e-5);
  EXPECT_TRUE(std::isnan(meter->measure(a, cv::Mat(size, CV_16UC1), overlap)));
  EXPECT_TRUE(std::isnan(meter->measure(a, b, cv::Rect(0, 0, 10, 10))));
}

// Every scale and depth against the OpenCV reference (ssim(): five
// GaussianBlur calls) on the float block means, with 16-bit images that use
// the whole range.
TEST(SsimMeter, EveryScaleAndDepthMatchesTheReference) {
  const cv::Size size(648, 488);
  const cv::Rect overlap(13, 9, 603, 459);  // odd sizes: the meter trims to whole blocks
  for (const int type : {CV_8UC1, CV_16UC1}) {
    cv::Mat a = texture(size, 11);
    cv::Mat b = withNoise(a, 9.0, 12);
    if (type == CV_16UC1) {
      a.convertTo(a, CV_16U, 250.0);
      b.convertTo(b, CV_16U, 250.0);
    }
    for (const int k : {1, 2, 4}) {
      QualityOptions o;
      o.downscale = k;
      Result<SsimMeter> meter = SsimMeter::create(o, size, type);
      ASSERT_TRUE(meter) << meter.message();
      const cv::Rect used(overlap.x, overlap.y, overlap.width - overlap.width % k,
                          overlap.height - overlap.height % k);
      cv::Mat fa, fb, sa, sb;
      a(used).convertTo(fa, CV_32F);
      b(used).convertTo(fb, CV_32F);
      cv::resize(fa, sa, cv::Size(used.width / k, used.height / k), 0, 0, cv::INTER_AREA);
      cv::resize(fb, sb, cv::Size(used.width / k, used.height / k), 0, 0, cv::INTER_AREA);
      const double range = type == CV_8UC1 ? 255.0 : 65535.0;
      const double want = ssim(sa, sb, range);
      const double got = meter->measure(a, b, overlap);
      EXPECT_NEAR(got, want, 1e-5) << "type " << type << " scale " << k;
      EXPECT_LT(got, 0.999) << "the noise must cost something";
    }
  }
}

TEST(QualitySummary, KeepsMeanAndMinOverTheWindow) {
  QualitySummary s(3, 0.8);
  EXPECT_EQ(s.stats().windowCount, 0);
  for (double v : {0.9, 0.7, 0.95, 0.85}) s.push(v);
  s.push(std::nan(""));
  const QualityStats st = s.stats();
  EXPECT_EQ(st.count, 4u);
  EXPECT_EQ(st.flagged, 1u);
  EXPECT_EQ(st.windowCount, 3);
  EXPECT_DOUBLE_EQ(st.last, 0.85);
  EXPECT_NEAR(st.mean, (0.7 + 0.95 + 0.85) / 3.0, 1e-12);
  EXPECT_DOUBLE_EQ(st.min, 0.7);
}

TEST(QualityOptions, ValidatedByField) {
  QualityOptions o;
  o.downscale = 0;
  EXPECT_NE(validateQualityOptions(o).message().find("'downscale'"), std::string::npos);
  o = {};
  o.flagBelow = 2.0;
  EXPECT_NE(validateQualityOptions(o).message().find("'flag_below'"), std::string::npos);
  EXPECT_TRUE(validateQualityOptions({}));
}

}  // namespace
}  // namespace alignd
