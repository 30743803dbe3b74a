#include "daemon/align/disparity_tracker.h"

#include <algorithm>
#include <cfloat>
#include <cmath>
#include <cstdint>
#include <random>
#include <span>
#include <thread>
#include <utility>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "daemon/align/rig_aligner.h"
#include "tools/simulate/ground_scene.h"
#include "tools/simulate/ground_truth.h"
#include "tools/simulate/ray_caster.h"
#include "tools/simulate/reference_rig.h"

namespace alignd {
namespace {

// A band-limited texture (a sum of random plane waves, wavelengths 3-120 px)
// evaluated at x - shiftX(x, y): an exact sub-pixel shift with no
// interpolation, plus Gaussian noise of `noise` DN.
struct Texture {
  struct Wave {
    double kx, ky, phase, amp;
  };
  std::vector<Wave> waves;
  explicit Texture(std::uint64_t seed, double contrast = 1.0) {
    std::mt19937_64 rng(seed);
    std::uniform_real_distribution<double> u(0.0, 1.0);
    for (int i = 0; i < 80; ++i) {
      const double wavelength = 3.0 * std::pow(40.0, u(rng));
      const double angle = u(rng) * CV_PI;
      const double k = 2.0 * CV_PI / wavelength;
      waves.push_back({k * std::cos(angle), k * std::sin(angle), u(rng) * 2.0 * CV_PI,
                       contrast * 6.0 * std::sqrt(wavelength / 10.0)});
    }
  }
  // sin(kx·xs + ky·y + phase) = sin(kx·xs)·cos(ky·y + phase) + cos(kx·xs)·sin(ky·y + phase):
  // the x factors are tabulated per column and reused by every row whose shifts are the row
  // before's (a shift that does not depend on y), the y factors once per row. A row with other
  // shifts is summed wave by wave.
  template <typename ShiftFn>
  cv::Mat render(cv::Size size, ShiftFn shiftX, double noise, std::uint64_t noiseSeed) const {
    const auto w = static_cast<std::size_t>(size.width);
    cv::Mat out(size, CV_8UC1);
    std::mt19937_64 rng(noiseSeed);
    std::normal_distribution<double> n(0.0, 1.0);
    std::vector<double> xs(w), tabulatedXs, sinX(waves.size() * w), cosX(waves.size() * w), v(w);
    for (int y = 0; y < size.height; ++y) {
      for (std::size_t x = 0; x < w; ++x)
        xs[x] = static_cast<double>(x) - shiftX(static_cast<int>(x), y);
      std::fill(v.begin(), v.end(), 128.0);
      if (y == 0 || xs == tabulatedXs) {
        if (y == 0) {
          for (std::size_t i = 0; i < waves.size(); ++i) {
            for (std::size_t x = 0; x < w; ++x) {
              sinX[i * w + x] = std::sin(waves[i].kx * xs[x]);
              cosX[i * w + x] = std::cos(waves[i].kx * xs[x]);
            }
          }
          tabulatedXs = xs;
        }
        for (std::size_t i = 0; i < waves.size(); ++i) {
          const Wave& wave = waves[i];
          const double a = wave.amp * std::cos(wave.ky * y + wave.phase);
          const double b = wave.amp * std::sin(wave.ky * y + wave.phase);
          const double* sx = &sinX[i * w];
          const double* cx = &cosX[i * w];
          for (std::size_t x = 0; x < w; ++x) v[x] += a * sx[x] + b * cx[x];
        }
      } else {
        for (const Wave& wave : waves) {
          for (std::size_t x = 0; x < w; ++x) {
            v[x] += wave.amp * std::sin(wave.kx * xs[x] + wave.ky * y + wave.phase);
          }
        }
      }
      auto* row = out.ptr<std::uint8_t>(y);
      for (std::size_t x = 0; x < w; ++x)
        row[x] = cv::saturate_cast<std::uint8_t>(v[x] + noise * n(rng));
    }
    return out;
  }
};

const cv::Size kSize(640, 512);
const cv::Rect kOverlap(12, 10, 616, 490);

DisparityTracker makeTracker(const TrackerOptions& o = {}, double initial = 0.0) {
  Result<DisparityTracker> t = DisparityTracker::create(o, kSize, CV_8UC1, {1.0, 0.0}, initial);
  EXPECT_TRUE(t) << t.message();
  return std::move(t).value();
}

// other(x) = ref(x - s): the other camera's content moved right by s, i.e.
// the disparity in use is s larger than the true one: residual = -s.
TEST(DisparityTracker, RecoversKnownSubPixelShift) {
  const Texture tex(7);
  const cv::Mat ref = tex.render(
      kSize, [](int, int) { return 0.0; }, 1.0, 1);
  for (double s : {-2.6, -0.73, -0.25, 0.0, 0.18, 0.5, 1.37, 3.9}) {
    SCOPED_TRACE("shift " + std::to_string(s));
    const cv::Mat other = tex.render(
        kSize, [s](int, int) { return s; }, 1.0, 2);
    DisparityTracker tracker = makeTracker();
    const DisparityMeasurement m = tracker.measure(ref, other, kOverlap, 10.0);
    ASSERT_TRUE(m.valid);
    EXPECT_NEAR(m.residualPx, -s, 0.05);
    EXPECT_NEAR(m.disparityPx, 10.0 - s, 0.05);
    EXPECT_EQ(m.confidentTiles, m.tiles);
    EXPECT_GT(m.confidence, 0.3);
  }
}

TEST(DisparityTracker, AccurateAtEveryDownscaleAndBand) {
  const Texture tex(11);
  const double s = 0.62;
  const cv::Mat ref = tex.render(
      kSize, [](int, int) { return 0.0; }, 1.0, 3);
  const cv::Mat other = tex.render(
      kSize, [s](int, int) { return s; }, 1.0, 4);
  for (int k : {1, 2, 4}) {
    for (double band : {0.5, 1.0}) {
      SCOPED_TRACE("downscale " + std::to_string(k) + " band " + std::to_string(band));
      TrackerOptions o;
      o.downscale = k;
      o.band = band;
      o.tileSize = k == 4 ? 32 : 64;
      DisparityTracker tracker = makeTracker(o);
      const DisparityMeasurement m = tracker.measure(ref, other, kOverlap, 0.0);
      ASSERT_TRUE(m.valid);
      EXPECT_NEAR(m.residualPx, -s, 0.05);
    }
  }
}

// Raised objects are closer: larger true disparity, so their content in the
// other camera lies further left once aligned for the ground (other(x) =
// ref(x + extra)). 30 % of the width in three strips.
TEST(DisparityTracker, FollowsTheGroundWhenThirtyPercentIsRaised) {
  const Texture tex(5);
  const double ground = 0.4;  // disparity in use 0.4 px too large for the ground
  const double raised = 2.5;  // trees: 2.5 px more disparity than the ground
  auto inTree = [](int x) {
    return (x >= 60 && x < 124) || (x >= 300 && x < 364) || (x >= 500 && x < 564);
  };
  const cv::Mat ref = tex.render(
      kSize, [](int, int) { return 0.0; }, 1.0, 5);
  const cv::Mat other = tex.render(
      kSize, [&](int x, int) { return inTree(x) ? ground - raised : ground; }, 1.0, 6);
  TrackerOptions o;
  o.downscale = 1;
  DisparityTracker tracker = makeTracker(o);
  const DisparityMeasurement m = tracker.measure(ref, other, kOverlap, 20.0);
  ASSERT_TRUE(m.valid);
  EXPECT_NEAR(m.residualPx, -ground, 0.05);
  EXPECT_LT(m.groundTiles, m.confidentTiles);  // the raised tiles were seen and left out
  EXPECT_GE(m.groundTiles, m.confidentTiles / 2);
}

// A tree filling most of the frame, `raisedPx` above the ground: the ground
// shows in two strips, about a fifth of the tiles, with the disparity in use
// 0.4 px too large for it (the expected residual -0.4 px).
DisparityMeasurement measureUnderALargeTree(double raisedPx, const TrackerOptions& o) {
  const Texture tex(9);
  auto onGround = [](int x) { return (x >= 80 && x < 176) || (x >= 400 && x < 496); };
  const cv::Mat ref = tex.render(
      kSize, [](int, int) { return 0.0; }, 1.0, 7);
  const cv::Mat other = tex.render(
      kSize, [&](int x, int) { return onGround(x) ? 0.4 : 0.4 - raisedPx; }, 1.0, 8);
  DisparityTracker tracker = makeTracker(o);
  return tracker.measure(ref, other, kOverlap, 20.0);
}

// The lower quartile of the tiles lies on the tree; the ground is still the
// lowest dense cluster.
TEST(DisparityTracker, FollowsTheGroundWhenEightyPercentIsRaised) {
  TrackerOptions o;
  o.downscale = 1;
  const DisparityMeasurement m = measureUnderALargeTree(2.5, o);
  ASSERT_TRUE(m.valid);
  EXPECT_NEAR(m.residualPx, -0.4, 0.05);
  EXPECT_LT(m.groundTiles, m.confidentTiles / 2);  // most tiles were the tree's
  EXPECT_GE(m.groundTiles, o.minTiles);
}

// The same with the tree only 0.75 px above the ground (a 10-20 m tree seen
// from 120 m: 1-2.5 px at the benchmark rig's 12.6 px): the ground cluster
// lies between one and two cluster widths (0.5 px) below the quartile's.
TEST(DisparityTracker, FollowsTheGroundUnderALowTreeFillingMostOfTheFrame) {
  TrackerOptions o;
  o.downscale = 1;
  const DisparityMeasurement m = measureUnderALargeTree(0.75, o);
  ASSERT_TRUE(m.valid);
  EXPECT_NEAR(m.residualPx, -0.4, 0.05);
  EXPECT_LT(m.groundTiles, m.confidentTiles / 2);
}

TEST(DisparityTracker, RejectsTexturelessInput) {
  const Texture flat(3, 0.0);  // no waves: 128 plus noise
  const cv::Mat ref = flat.render(
      kSize, [](int, int) { return 0.0; }, 0.5, 7);
  const cv::Mat other = flat.render(
      kSize, [](int, int) { return 0.0; }, 0.5, 8);
  DisparityTracker tracker = makeTracker();
  const DisparityMeasurement m = tracker.measure(ref, other, kOverlap, 5.0);
  EXPECT_FALSE(m.valid);
  EXPECT_GT(m.tiles, 0);
  EXPECT_EQ(m.confidentTiles, 0);
  // Pure noise with texture above the floor: the correlation peak is weak.
  const cv::Mat noisyA = flat.render(
      kSize, [](int, int) { return 0.0; }, 8.0, 9);
  const cv::Mat noisyB = flat.render(
      kSize, [](int, int) { return 0.0; }, 8.0, 10);
  const DisparityMeasurement n = tracker.measure(noisyA, noisyB, kOverlap, 5.0);
  EXPECT_FALSE(n.valid);
  EXPECT_EQ(n.confidentTiles, 0);
  const DisparityTracker::Update u = tracker.update(noisyA, noisyB, kOverlap, 5.0, 0);
  EXPECT_FALSE(u.changed);
  EXPECT_DOUBLE_EQ(u.newDisparityPx, 0.0);
}

TEST(DisparityTracker, RejectsImagesOfTheWrongSizeOrType) {
  DisparityTracker tracker = makeTracker();
  const cv::Mat ref(kSize, CV_8UC1, cv::Scalar(0));
  EXPECT_FALSE(tracker.measure(ref, cv::Mat(kSize, CV_16UC1), kOverlap, 0.0).valid);
  EXPECT_FALSE(tracker.measure(ref, cv::Mat(320, 256, CV_8UC1), kOverlap, 0.0).valid);
}

TEST(DisparityTracker, OptionsAreValidatedByField) {
  TrackerOptions o;
  o.downscale = 3;
  Status s = validateTrackerOptions(o);
  ASSERT_FALSE(s);
  EXPECT_NE(s.message().find("'downscale'"), std::string::npos) << s.message();
  o = {};
  o.tileSize = 48;
  EXPECT_NE(validateTrackerOptions(o).message().find("'tile_size'"), std::string::npos);
  o = {};
  o.maxRatePxPerS = 0.0;
  EXPECT_NE(validateTrackerOptions(o).message().find("'max_rate_px_per_s'"), std::string::npos);
  o = {};
  o.maxClimbRateMps = -1.0;
  EXPECT_NE(validateTrackerOptions(o).message().find("'max_climb_rate_mps'"), std::string::npos);
  o = {};
  o.predictIntervals = 11.0;
  EXPECT_NE(validateTrackerOptions(o).message().find("'predict_intervals'"), std::string::npos);
  o = {};
  o.band = 1.5;
  EXPECT_FALSE(DisparityTracker::create(o, kSize, CV_8UC1, {1, 0}, 0.0));
  EXPECT_FALSE(DisparityTracker::create({}, cv::Size(64, 64), CV_8UC1, {1, 0}, 0.0));
  EXPECT_FALSE(DisparityTracker::create({}, kSize, CV_8UC1, {0, 0}, 0.0));
  EXPECT_TRUE(DisparityTracker::create({}, kSize, CV_16UC1, {0, 1}, 0.0));
}

TEST(DisparityTracker, FitsADisparityPlane) {
  const Texture tex(13);
  // True residual varies across the image: s(x, y) = 0.3 + 0.002·x - 0.001·y.
  auto shift = [](int x, int y) { return 0.3 + 0.002 * x - 0.001 * y; };
  const cv::Mat ref = tex.render(
      kSize, [](int, int) { return 0.0; }, 1.0, 11);
  const cv::Mat other = tex.render(kSize, shift, 1.0, 12);
  TrackerOptions o;
  o.fitPlane = true;
  o.band = 1.0;
  o.groundClusterPx = 1.0;
  DisparityTracker tracker = makeTracker(o);
  const DisparityMeasurement m = tracker.measure(ref, other, kOverlap, 10.0);
  ASSERT_TRUE(m.valid);
  ASSERT_TRUE(m.plane.valid);
  EXPECT_NEAR(m.plane.b, -0.002, 2e-4);
  EXPECT_NEAR(m.plane.c, 0.001, 2e-4);
  for (cv::Point p : {cv::Point(100, 100), cv::Point(540, 400), cv::Point(320, 256)}) {
    EXPECT_NEAR(m.plane.at(p.x, p.y), 10.0 - shift(p.x, p.y), 0.08) << p;
  }
}

// --- the time filter --------------------------------------------------------

constexpr std::int64_t kSecond = 1'000'000'000;

TEST(DisparityFilter, ConvergesOnNoisyMeasurements) {
  DisparityFilter f(5, 3.0, 5.0);
  std::mt19937_64 rng(1);
  std::normal_distribution<double> noise(0.0, 0.03);
  EXPECT_FALSE(f.ready());
  for (int i = 0; i < 30; ++i) {
    f.push(12.0 + noise(rng), i * kSecond / 5);
    if (i < 2) {
      EXPECT_FALSE(f.ready());
    } else {
      ASSERT_TRUE(f.ready());
      EXPECT_NEAR(f.value(), 12.0, 0.1);
    }
  }
}

TEST(DisparityFilter, RejectsASpike) {
  DisparityFilter f(5, 3.0, 100.0);
  for (int i = 0; i < 6; ++i) EXPECT_TRUE(f.push(8.0 + 0.01 * (i % 2), i * kSecond));
  EXPECT_FALSE(f.push(14.0, 6 * kSecond));
  // Replaced by the window's line at that time: 6 px of spike move the
  // output by hundredths.
  EXPECT_NEAR(f.value(), 8.0, 0.05);
  EXPECT_TRUE(f.push(8.01, 7 * kSecond));
  EXPECT_NEAR(f.value(), 8.01, 1e-9);
}

TEST(DisparityFilter, RateLimitsAStep) {
  const double rate = 2.0;
  DisparityFilter f(3, 3.0, rate);
  std::int64_t t = 0;
  for (int i = 0; i < 3; ++i, t += kSecond) f.push(10.0, t);
  ASSERT_TRUE(f.ready());
  EXPECT_DOUBLE_EQ(f.value(), 10.0);
  const std::int64_t lastTen = t - kSecond;
  double previous = f.value();
  int steps = 0;
  while (f.value() < 20.0 - 1e-9 && steps < 20) {
    f.push(20.0, t);
    // 0.5 s apart. Since the last measurement of 10 px the output moved at
    // most the rate limit times the time since: the first 20 is an outlier
    // (not taken: the output stays), then the window follows and the output
    // moves 3 px (1.5 s since the last 10), then 1 px per measurement.
    EXPECT_LE(f.value() - 10.0, rate * static_cast<double>(t - lastTen) * 1e-9 + 1e-9);
    EXPECT_GE(f.value(), previous);
    t += kSecond / 2;
    previous = f.value();
    ++steps;
  }
  EXPECT_NEAR(f.value(), 20.0, 1e-9);
  EXPECT_EQ(steps, 9);
}

// f·B of the reference rig (px·m): 9434 px focal length, 0.15 m baseline.
constexpr double kFocalBaselinePxM = 9434.0 * 0.15;

// A fast descent: d rises at 7.5 px/s from 25 px (56.6 m; 17 m/s there,
// slowing to 3.5 m/s at 55 px), measured every 0.4 s (every other frame at
// 5 FPS) with 0.03 px of noise and one 3 px spike (a tree passing under a
// tile cluster). The old filter (median Hampel, 5 px/s limit) fell behind by
// 2.5 px per second of descent.
TEST(DisparityFilter, FollowsARampOfSevenAndAHalfPixelsPerSecond) {
  const double rate = 7.5;
  const double interval = 0.4;
  const auto intervalNs = static_cast<std::int64_t>(interval * kSecond);
  DisparityFilter f(5, 3.0, 5.0, 20.0, kFocalBaselinePxM);
  std::mt19937_64 rng(3);
  std::normal_distribution<double> noise(0.0, 0.03);
  auto truth = [&](int i) { return 25.0 + rate * interval * i; };
  int spikes = 0;
  for (int i = 0; i < 11; ++i) {
    const bool spike = i == 7;
    const bool inlier = f.push(truth(i) + noise(rng) + (spike ? 3.0 : 0.0), i * intervalNs);
    if (spike) {
      EXPECT_FALSE(inlier) << "the spike at measurement " << i;
      spikes += !inlier;
    }
    if (i < 2) continue;
    ASSERT_TRUE(f.ready());
    if (i < 4) continue;  // the window needs four measurements to see a line
    // Settled: no lag at the measurement; along the trend one interval ahead
    // (when new maps come into use) within 0.2 px of where the ground is then.
    EXPECT_NEAR(f.value(), truth(i), 0.12) << "measurement " << i;
    EXPECT_NEAR(f.trendPxPerS(), rate, 0.3) << "measurement " << i;
    EXPECT_NEAR(f.predict((i + 1) * intervalNs), truth(i + 1), 0.2) << "measurement " << i;
  }
  EXPECT_EQ(spikes, 1);
}

// Climbing and descending (as the benchmark climb does): the disparity goes
// as a cosine between 16 and 30 px, 12 s a period, up to 3.7 px/s, measured
// every 0.4 s (every other set at 5 FPS) with 0.03 px of noise. At each turn
// the first measurements are off the window's line: if they were all taken
// as outliers, the output would go on along the old trend while the ground
// turned, and then come back at no more than the rate limit.
TEST(DisparityFilter, FollowsTheTurnsOfAClimbAndDescent) {
  const double interval = 0.4;
  const auto intervalNs = static_cast<std::int64_t>(interval * kSecond);
  DisparityFilter f(5, 3.0, 5.0, 20.0, kFocalBaselinePxM);
  std::mt19937_64 rng(5);
  std::normal_distribution<double> noise(0.0, 0.03);
  auto truth = [&](int i) { return 23.0 + 7.0 * std::cos(2.0 * CV_PI * interval * i / 12.0); };
  double worst = 0.0;
  for (int i = 0; i < 60; ++i) {
    f.push(truth(i) + noise(rng), i * intervalNs);
    if (i >= 4) worst = std::max(worst, std::abs(f.value() - truth(i)));
  }
  std::printf("worst |filter - truth| %.3f px\n", worst);
  EXPECT_LT(worst, 0.5);
}

TEST(DisparityFilter, RateLimitComesFromTheClimbRate) {
  DisparityFilter f(5, 3.0, 5.0, 10.0, kFocalBaselinePxM);
  // |dd/dt| = d²·v/(f·B): 20 px at 10 m/s is 2.83 px/s.
  EXPECT_NEAR(f.rateLimitPxPerS(20.0), 400.0 * 10.0 / kFocalBaselinePxM, 1e-9);
  EXPECT_NEAR(f.rateLimitPxPerS(40.0), 4.0 * f.rateLimitPxPerS(20.0), 1e-9);
  // Without f·B the constant limit applies.
  EXPECT_DOUBLE_EQ(DisparityFilter(5, 3.0, 5.0).rateLimitPxPerS(20.0), 5.0);
  // A jump no platform can make moves the output at the limit only.
  std::int64_t t = 0;
  for (int i = 0; i < 5; ++i, t += kSecond / 5) f.push(20.0 + 0.01 * (i % 2), t);
  const double before = f.value();
  for (int i = 0; i < 5; ++i, t += kSecond / 5) f.push(30.0, t);
  // 1 s at no more than the limit at 30 px (6.4 px/s).
  EXPECT_GT(f.value(), 20.5);
  EXPECT_LE(f.value() - before, f.rateLimitPxPerS(30.0) * 1.0 + 1e-9);
  EXPECT_LT(f.value(), 30.0 - 1.0);
}

TEST(DisparityFilter, DoesNotExtrapolateAStep) {
  // A roof coming under the cameras is a step, not a climb: no overshoot.
  DisparityFilter f(5, 3.0, 100.0);
  std::int64_t t = 0;
  for (int i = 0; i < 6; ++i, t += kSecond) f.push(15.0 + 0.005 * (i % 2), t);
  double highest = 0.0;
  for (int i = 0; i < 8; ++i, t += kSecond) {
    f.push(15.35, t);
    highest = std::max(highest, f.predict(t + kSecond));
  }
  EXPECT_NEAR(f.value(), 15.35, 1e-9);
  EXPECT_LE(highest, 15.35 + 1e-9);
  EXPECT_DOUBLE_EQ(f.trendPxPerS(), 0.0);
}

TEST(DisparityTracker, ReportsANewDisparityOnlyBeyondTheThreshold) {
  const Texture tex(17);
  const cv::Mat ref = tex.render(
      kSize, [](int, int) { return 0.0; }, 1.0, 13);
  const cv::Mat same = tex.render(
      kSize, [](int, int) { return 0.0; }, 1.0, 14);
  const cv::Mat off = tex.render(
      kSize, [](int, int) { return -0.35; }, 1.0, 15);
  TrackerOptions o;
  o.window = 3;
  DisparityTracker tracker = makeTracker(o, 15.0);
  std::int64_t t = 0;
  // In use 15.0 and right: never changes.
  for (int i = 0; i < 5; ++i, t += kSecond) {
    const DisparityTracker::Update u = tracker.update(ref, same, kOverlap, 15.0, t);
    EXPECT_TRUE(u.measurement.valid);
    EXPECT_FALSE(u.changed);
    EXPECT_DOUBLE_EQ(u.newDisparityPx, 15.0);
  }
  // The ground moved closer: 0.35 px more disparity. Reported once the window
  // follows, and not again while the maps are being rebuilt.
  int changes = 0;
  for (int i = 0; i < 6; ++i, t += kSecond) {
    const DisparityTracker::Update u = tracker.update(ref, off, kOverlap, 15.0, t);
    if (u.changed) {
      ++changes;
      EXPECT_NEAR(u.newDisparityPx, 15.35, 0.05);
    }
  }
  EXPECT_EQ(changes, 1);
  EXPECT_NEAR(tracker.requested(), 15.35, 0.05);
  EXPECT_TRUE(tracker.due(0));
  EXPECT_FALSE(tracker.due(1));
  EXPECT_TRUE(tracker.due(2));
}

// --- against the simulator, through the real fused maps --------------------

class SimulatedPair : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    rig_ = new RigCalibration(sim::referenceRig(kSize));
    caster_ = new sim::RayCaster(*rig_, 2);
  }
  static void TearDownTestSuite() {
    delete caster_;
    delete rig_;
  }
  // Renders both cameras at `altitude` over `scene` and aligns them with maps
  // at disparity `inUse`.
  static void alignedPair(const RigAligner& aligner, const sim::GroundScene& scene,
                          const sim::RigPose& pose, double inUse, cv::Mat* ref, cv::Mat* other,
                          cv::Rect* overlap) {
    sim::RenderSettings settings;
    settings.noiseSigmaDn = 1.0;
    settings.noiseSeed = 3;
    settings.response = {sim::CameraResponse{1.0, 0.0}, sim::CameraResponse{1.03, 2.0}};
    const cv::Mat raw0 = caster_->renderGround(0, pose, scene, settings, 1);
    const cv::Mat raw1 = caster_->renderGround(1, pose, scene, settings, 1);
    std::unique_ptr<MapSet> maps = aligner.buildMaps(inUse);
    ASSERT_TRUE(maps);
    ref->create(kSize, CV_8UC1);
    other->create(kSize, CV_8UC1);
    ASSERT_TRUE(maps->maps[0].apply(raw0, *ref));
    ASSERT_TRUE(maps->maps[1].apply(raw1, *other));
    *overlap = maps->validOverlap;
  }
  static RigCalibration* rig_;
  static sim::RayCaster* caster_;
};
RigCalibration* SimulatedPair::rig_ = nullptr;
sim::RayCaster* SimulatedPair::caster_ = nullptr;

TEST_F(SimulatedPair, RecoversTheDisparityErrorOfFlatGround) {
  Result<RigAligner> aligner = RigAligner::create(*rig_);
  ASSERT_TRUE(aligner) << aligner.message();
  const sim::GroundScene scene(21);
  const sim::RigPose pose = sim::RigPose::nadir(0.0, 0.0, 80.0, 0.4, -0.3, 0.2);
  const double truth = sim::trueDisparity(aligner.value(), sim::groundPlaneInCam0(pose));
  ASSERT_GT(truth, 10.0);
  for (double error : {-1.3, 0.42}) {
    SCOPED_TRACE("error " + std::to_string(error));
    cv::Mat ref, other;
    cv::Rect overlap;
    alignedPair(aligner.value(), scene, pose, truth + error, &ref, &other, &overlap);
    Result<DisparityTracker> tracker =
        DisparityTracker::create({}, kSize, CV_8UC1, aligner->shiftPerPixel(1), truth + error);
    ASSERT_TRUE(tracker);
    const DisparityMeasurement m = tracker->measure(ref, other, overlap, truth + error);
    ASSERT_TRUE(m.valid);
    EXPECT_NEAR(m.disparityPx, truth, 0.05);
    EXPECT_NEAR(m.residualPx, -error, 0.05);
    EXPECT_EQ(m.confidentTiles, m.tiles) << "median peak energy " << m.confidence;
  }
}

TEST_F(SimulatedPair, FollowsTheGroundUnderATree) {
  Result<RigAligner> aligner = RigAligner::create(*rig_);
  ASSERT_TRUE(aligner) << aligner.message();
  // A 15 m tree of 1.4 m radius at the side of a 5.4 m x 4.3 m footprint.
  const sim::GroundScene scene(22, {sim::Tree{{1.2, 0.3}, 1.4, 15.0}});
  const sim::RigPose pose = sim::RigPose::nadir(0.0, 0.0, 80.0);
  const cv::Mat mask = caster_->groundMask(0, pose, scene);
  const double raised = 1.0 - cv::countNonZero(mask) / static_cast<double>(mask.total());
  ASSERT_GT(raised, 0.2);
  ASSERT_LT(raised, 0.45);
  const double truth = sim::trueDisparity(aligner.value(), sim::groundPlaneInCam0(pose));
  const double inUse = truth - 0.3;
  cv::Mat ref, other;
  cv::Rect overlap;
  alignedPair(aligner.value(), scene, pose, inUse, &ref, &other, &overlap);
  TrackerOptions o;
  o.band = 1.0;
  Result<DisparityTracker> tracker =
      DisparityTracker::create(o, kSize, CV_8UC1, aligner->shiftPerPixel(1), inUse);
  ASSERT_TRUE(tracker);
  const DisparityMeasurement m = tracker->measure(ref, other, overlap, inUse);
  ASSERT_TRUE(m.valid);
  EXPECT_NEAR(m.disparityPx, truth, 0.05) << "raised fraction " << raised;
  EXPECT_LT(m.groundTiles, m.confidentTiles);  // tiles on the tree were left out
}

// --- the allocation-free building blocks of measure() -----------------------

cv::Mat randomImage(cv::Size size, int type, std::uint64_t seed) {
  cv::Mat img(size, type);
  cv::RNG rng(seed);
  const double top = type == CV_8UC1 ? 256.0 : (type == CV_16UC1 ? 65536.0 : 255.0);
  rng.fill(img, cv::RNG::UNIFORM, 0.0, top);
  return img;
}

double maxAbsDiff(const cv::Mat& a, const cv::Mat& b) {
  EXPECT_EQ(a.size(), b.size());
  EXPECT_EQ(a.type(), b.type());
  return cv::norm(a, b, cv::NORM_INF);
}

const cv::Size kOddAndEvenSizes[] = {{1, 1},   {2, 3},   {5, 4},    {6, 7},    {37, 23},
                                     {64, 48}, {65, 49}, {128, 33}, {333, 211}};

// 8- and 16-bit input: bit for bit cv::pyrDown of the float copy, at either
// destination size cv::pyrDown allows for odd sizes; and the rounding of
// cv::pyrDown's own 8/16-bit output is that of the exact sum: (sum + 128) >> 8.
TEST(PyrDownToFloat, IsBitExactWithOpenCvOnIntegerImages) {
  std::vector<float> rows(5 * 400);
  std::uint64_t seed = 1;
  for (int type : {CV_8UC1, CV_16UC1}) {
    for (const cv::Size size : kOddAndEvenSizes) {
      const cv::Mat src = randomImage(size, type, seed++);
      cv::Mat srcF;
      src.convertTo(srcF, CV_32F);
      for (const cv::Size dsize :
           {cv::Size((size.width + 1) / 2, (size.height + 1) / 2),
            cv::Size(std::max(1, size.width / 2), std::max(1, size.height / 2))}) {
        SCOPED_TRACE(::testing::Message() << "type " << type << " " << size << " -> " << dsize);
        cv::Mat expected;
        cv::pyrDown(srcF, expected, dsize);
        cv::Mat got(dsize, CV_32F, cv::Scalar(-1));
        ASSERT_TRUE(pyrDownToFloat(src, got, rows));
        EXPECT_EQ(maxAbsDiff(got, expected), 0.0);
        cv::Mat rounded;
        cv::pyrDown(src, rounded, dsize);
        cv::Mat sums;
        got.convertTo(sums, CV_64F, 256.0);
        cv::Mat ours(dsize, type);
        for (int y = 0; y < dsize.height; ++y) {
          for (int x = 0; x < dsize.width; ++x) {
            const auto sum = static_cast<std::int64_t>(sums.at<double>(y, x));
            ASSERT_EQ(static_cast<double>(sum), sums.at<double>(y, x));  // an exact integer
            const std::int64_t v = (sum + 128) >> 8;
            if (type == CV_8UC1) {
              ours.at<std::uint8_t>(y, x) = static_cast<std::uint8_t>(v);
            } else {
              ours.at<std::uint16_t>(y, x) = static_cast<std::uint16_t>(v);
            }
          }
        }
        EXPECT_EQ(maxAbsDiff(ours, rounded), 0.0);
      }
    }
  }
}

// Float input (the second level of downscale 4) and views into a larger
// image (rows with a stride, no neighbours used): cv::pyrDown to rounding.
TEST(PyrDownToFloat, MatchesOpenCvOnFloatImagesAndViews) {
  std::vector<float> rows(5 * 400);
  std::uint64_t seed = 100;
  for (const cv::Size size : kOddAndEvenSizes) {
    SCOPED_TRACE(::testing::Message() << size);
    const cv::Mat big = randomImage(size + cv::Size(9, 7), CV_32FC1, seed++);
    const cv::Mat src = big(cv::Rect(cv::Point(4, 3), size));
    const cv::Size dsize((size.width + 1) / 2, (size.height + 1) / 2);
    cv::Mat expected;
    cv::pyrDown(src.clone(), expected, dsize);
    cv::Mat got(dsize, CV_32F);
    ASSERT_TRUE(pyrDownToFloat(src, got, rows));
    EXPECT_LE(maxAbsDiff(got, expected), 255.0 * 4 * FLT_EPSILON);

    const cv::Mat src8 = randomImage(size + cv::Size(9, 7), CV_8UC1, seed++);
    const cv::Mat view8 = src8(cv::Rect(cv::Point(4, 3), size));
    cv::Mat view8F;
    view8.convertTo(view8F, CV_32F);
    cv::pyrDown(view8F, expected, dsize);
    ASSERT_TRUE(pyrDownToFloat(view8, got, rows));
    EXPECT_EQ(maxAbsDiff(got, expected), 0.0);
  }
}

TEST(PyrDownToFloat, RefusesWhatDoesNotFit) {
  std::vector<float> rows(5 * 10);
  const cv::Mat src = randomImage({20, 20}, CV_8UC1, 3);
  cv::Mat dst(10, 10, CV_32F);
  cv::Mat wrongSize(7, 10, CV_32F);
  cv::Mat wrongType(10, 10, CV_8UC1);
  EXPECT_TRUE(pyrDownToFloat(src, dst, rows));
  EXPECT_FALSE(pyrDownToFloat(src, wrongSize, rows));
  EXPECT_FALSE(pyrDownToFloat(src, wrongType, rows));
  EXPECT_FALSE(pyrDownToFloat(src, dst, std::span<float>(rows).first(49)));
  EXPECT_FALSE(pyrDownToFloat(randomImage({20, 20}, CV_16SC1, 4), dst, rows));
}

// Lanczos-4 taps at fraction f, normalised (the tracker's resampling kernel).
std::vector<float> lanczosTaps(double f) {
  std::vector<double> w(8);
  double sum = 0.0;
  for (int i = 0; i < 8; ++i) {
    const double x = (i - 3) - f;
    const double px = CV_PI * x;
    w[i] = std::abs(x) < 1e-9 ? 1.0 : 4.0 * std::sin(px) * std::sin(px / 4.0) / (px * px);
    sum += w[i];
  }
  std::vector<float> taps(8);
  for (int i = 0; i < 8; ++i) taps[i] = static_cast<float>(w[i] / sum);
  return taps;
}

// Against cv::sepFilter2D (CV_32F, anchor (3, 3), BORDER_REPLICATE) with the
// same kernels: the whole image, windows inside it, and windows reaching past
// its edges (compared with the filter of the replicate-padded image).
TEST(SeparableFilter, MatchesOpenCvSepFilter2D) {
  const cv::Point anchor(3, 3);
  std::vector<float> rows(200 * 200);
  std::uint64_t seed = 7;
  for (const cv::Size size : {cv::Size(50, 37), cv::Size(96, 96), cv::Size(9, 12)}) {
    const cv::Mat src = randomImage(size, CV_32FC1, seed++);
    for (const auto& [fx, fy] : {std::pair{0.0, 0.0}, {0.3, 0.71}, {0.5, 0.05}, {0.93, 0.5}}) {
      SCOPED_TRACE(::testing::Message() << size << " f " << fx << ", " << fy);
      const std::vector<float> kx = lanczosTaps(fx);
      const std::vector<float> ky = lanczosTaps(fy);
      cv::Mat expected;
      cv::sepFilter2D(src, expected, CV_32F, cv::Mat(kx).reshape(1, 1), cv::Mat(ky).reshape(1, 1),
                      anchor, 0.0, cv::BORDER_REPLICATE);
      cv::Mat got(size, CV_32F);
      ASSERT_TRUE(separableFilter(src, kx, ky, anchor, {0, 0}, got, rows));
      EXPECT_LE(maxAbsDiff(got, expected), 1e-4);

      // Windows whose taps cross the edge, and (the tracker's case) whose
      // taps all lie inside src.
      for (const cv::Rect inside :
           {cv::Rect(2, 3, size.width - 5, size.height - 4),
            cv::Rect(4, 3, std::max(1, size.width - 11), std::max(1, size.height - 10))}) {
        cv::Mat window(inside.size(), CV_32F);
        ASSERT_TRUE(separableFilter(src, kx, ky, anchor, inside.tl(), window, rows));
        EXPECT_LE(maxAbsDiff(window, expected(inside)), 1e-4) << inside;
      }

      constexpr int kPad = 12;
      cv::Mat padded;
      cv::copyMakeBorder(src, padded, kPad, kPad, kPad, kPad, cv::BORDER_REPLICATE);
      cv::Mat paddedExpected;
      cv::sepFilter2D(padded, paddedExpected, CV_32F, cv::Mat(kx).reshape(1, 1),
                      cv::Mat(ky).reshape(1, 1), anchor, 0.0, cv::BORDER_REPLICATE);
      const cv::Rect beyond(-6, -5, size.width + 9, size.height + 8);
      cv::Mat outer(beyond.size(), CV_32F);
      ASSERT_TRUE(separableFilter(src, kx, ky, anchor, beyond.tl(), outer, rows));
      EXPECT_LE(maxAbsDiff(outer, paddedExpected(beyond + cv::Point(kPad, kPad))), 1e-4);
    }
  }
  cv::Mat dst(10, 10, CV_32F);
  const std::vector<float> k = lanczosTaps(0.2);
  EXPECT_FALSE(separableFilter(randomImage({20, 20}, CV_8UC1, 1), k, k, anchor, {0, 0}, dst, rows));
  EXPECT_FALSE(separableFilter(randomImage({20, 20}, CV_32FC1, 1), k, k, anchor, {0, 0}, dst,
                               std::span<float>(rows).first(169)));
}

// The phase correlation as it was with OpenCV's DFTs (cv::dft of the
// windowed tiles, cv::mulSpectrums, whitening, inverse cv::dft with
// DFT_SCALE), peak, spread and 3x3 centroid as the tracker takes them.
cv::Point2d openCvPhaseCorrelate(const cv::Mat& a, const cv::Mat& b, double* energy,
                                 double* peakRatio) {
  const int n = a.cols;
  cv::Mat hann, ta, tb, sa, sb, cross, corr;
  cv::createHanningWindow(hann, cv::Size(n, n), CV_32F);
  cv::subtract(a, cv::mean(a), ta);
  cv::multiply(ta, hann, ta);
  cv::subtract(b, cv::mean(b), tb);
  cv::multiply(tb, hann, tb);
  cv::dft(ta, sa, cv::DFT_COMPLEX_OUTPUT);
  cv::dft(tb, sb, cv::DFT_COMPLEX_OUTPUT);
  cv::mulSpectrums(sb, sa, cross, 0, true);
  for (int y = 0; y < n; ++y) {
    auto* p = cross.ptr<cv::Vec2f>(y);
    for (int x = 0; x < n; ++x) {
      const float m = std::sqrt(p[x][0] * p[x][0] + p[x][1] * p[x][1]);
      p[x] = m > 1e-12f ? p[x] / m : cv::Vec2f(0.0f, 0.0f);
    }
  }
  cv::dft(cross, corr, cv::DFT_INVERSE | cv::DFT_SCALE | cv::DFT_REAL_OUTPUT);
  cv::Point peak;
  double peakValue = 0.0;
  cv::minMaxLoc(corr, nullptr, &peakValue, nullptr, &peak);
  double side = 0.0, side2 = 0.0;
  int sideCount = 0;
  for (int y = 0; y < n; ++y) {
    const int dy = std::min((y - peak.y + n) % n, (peak.y - y + n) % n);
    for (int x = 0; x < n; ++x) {
      const int dx = std::min((x - peak.x + n) % n, (peak.x - x + n) % n);
      if (dx <= 2 && dy <= 2) continue;
      const double v = corr.at<float>(y, x);
      side += v;
      side2 += v * v;
      ++sideCount;
    }
  }
  const double sideMean = side / sideCount;
  *peakRatio =
      (peakValue - sideMean) / std::sqrt(std::max(side2 / sideCount - sideMean * sideMean, 1e-18));
  double sum = 0.0, sx = 0.0, sy = 0.0;
  for (int dy = -1; dy <= 1; ++dy) {
    for (int dx = -1; dx <= 1; ++dx) {
      const double v = std::max(0.0f, corr.at<float>((peak.y + dy + n) % n, (peak.x + dx + n) % n));
      sum += v;
      sx += v * dx;
      sy += v * dy;
    }
  }
  *energy = sum;
  double px = peak.x > n / 2 ? peak.x - n : peak.x;
  double py = peak.y > n / 2 ? peak.y - n : peak.y;
  if (sum > 0.0) {
    px += sx / sum;
    py += sy / sum;
  }
  return {px, py};
}

// Tiles of a texture moved by known sub-pixel amounts, along x and (the
// images transposed) along y, at every tile size: the FFTW phase correlation
// finds the shift OpenCV's DFTs found, within 1e-3 px, with the same energy
// and peak ratio.
TEST(DisparityTracker, PhaseCorrelationMatchesOpenCvDfts) {
  const Texture tex(23);
  const cv::Size size(300, 300);
  cv::Mat ref;
  tex.render(
         size, [](int, int) { return 0.0; }, 1.0, 1)
      .convertTo(ref, CV_32F);
  for (int tileSize : {16, 32, 64, 128, 256}) {
    TrackerOptions o;
    o.tileSize = tileSize;
    o.downscale = 1;
    DisparityTracker tracker = makeTracker(o);
    for (double s : {-3.3, -0.6, 0.0, 0.27, 0.5, 1.81}) {
      cv::Mat other;
      tex.render(
             size, [s](int, int) { return s; }, 1.0, 2)
          .convertTo(other, CV_32F);
      for (bool transposed : {false, true}) {
        SCOPED_TRACE(::testing::Message()
                     << "tile " << tileSize << " shift " << s << (transposed ? " along y" : ""));
        const cv::Mat r = transposed ? cv::Mat(ref.t()) : ref;
        const cv::Mat b = transposed ? cv::Mat(other.t()) : other;
        const cv::Rect tile(20, 22, tileSize, tileSize);
        double energy = 0.0, ratio = 0.0, refEnergy = 0.0, refRatio = 0.0;
        const cv::Point2d got = tracker.phaseCorrelate(r(tile), b(tile), &energy, &ratio);
        const cv::Point2d expected = openCvPhaseCorrelate(r(tile), b(tile), &refEnergy, &refRatio);
        EXPECT_NEAR(got.x, expected.x, 1e-3);
        EXPECT_NEAR(got.y, expected.y, 1e-3);
        EXPECT_NEAR(energy, refEnergy, 1e-4);
        EXPECT_NEAR(ratio, refRatio, 1e-3 * refRatio);
        // And it is the shift that was made, up to one pass's sub-pixel bias
        // (up to 0.4 px on 16 px tiles: measure() refines it away).
        EXPECT_NEAR(transposed ? got.y : got.x, s, 0.5);
        EXPECT_NEAR(transposed ? got.x : got.y, 0.0, 0.2);
      }
    }
  }
}

// Trackers own FFTW plans: moved around (a vector growing) they measure as
// a fresh one does, and several threads may create, use and destroy them at
// once (the planner is serialised inside).
TEST(DisparityTracker, MovesAndIsCreatedOnSeveralThreadsAtOnce) {
  const Texture tex(31);
  const cv::Mat ref = tex.render(
      kSize, [](int, int) { return 0.0; }, 1.0, 3);
  const cv::Mat other = tex.render(
      kSize, [](int, int) { return 0.8; }, 1.0, 4);
  DisparityTracker fresh = makeTracker();
  const DisparityMeasurement expected = fresh.measure(ref, other, kOverlap, 10.0);
  ASSERT_TRUE(expected.valid);

  std::vector<DisparityTracker> trackers;
  for (int i = 0; i < 5; ++i) trackers.push_back(makeTracker());
  DisparityTracker assigned = makeTracker();
  assigned = std::move(trackers[2]);
  trackers[2] = makeTracker();
  for (DisparityTracker* t : {&trackers[0], &trackers[2], &trackers[4], &assigned}) {
    const DisparityMeasurement m = t->measure(ref, other, kOverlap, 10.0);
    EXPECT_EQ(m.residualPx, expected.residualPx);
    EXPECT_EQ(m.groundTiles, expected.groundTiles);
  }

  std::vector<std::thread> threads;
  std::vector<double> residuals(4, 0.0);
  for (std::size_t k = 0; k < residuals.size(); ++k) {
    threads.emplace_back([&, k] {
      for (int round = 0; round < 3; ++round) {
        TrackerOptions o;
        o.tileSize = round == 1 ? 32 : 64;  // plans of two sizes interleaved
        Result<DisparityTracker> t = DisparityTracker::create(o, kSize, CV_8UC1, {1.0, 0.0}, 0.0);
        if (!t) return;
        const DisparityMeasurement m = t->measure(ref, other, kOverlap, 10.0);
        if (round != 1) residuals[k] = m.valid ? m.residualPx : 1e9;
      }
    });
  }
  for (std::thread& t : threads) t.join();
  for (double r : residuals) EXPECT_EQ(r, expected.residualPx);
}

}  // namespace
}  // namespace alignd
