#include "daemon/align/disparity_tracker.h"

#include <fftw3.h>

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <mutex>
#include <string>

#include <opencv2/imgproc.hpp>

namespace alignd {

namespace {

constexpr int kRefinements = 2;  // resample-and-correlate passes after the first
constexpr int kLanczosTaps = 8;
constexpr int kLanczosAnchor = 3;  // tap i sits at offset i - 3

// FFTW's planner (plan creation and destruction) is not thread safe, the
// execution of a plan is: every tracker plans and destroys under this mutex.
std::mutex& fftwPlannerMutex() {
  static std::mutex m;
  return m;
}

// BORDER_REFLECT_101 (cv::borderInterpolate's rule), len >= 1.
int reflect101(int p, int len) {
  if (len == 1) return 0;
  while (p < 0 || p >= len) p = p < 0 ? -p : 2 * len - 2 - p;
  return p;
}

// One row of the pyramid's horizontal pass: row[x] from src[2x - 2 .. 2x + 2].
// The order of the additions is cv::pyrDown's vectorised one; for integer
// input every partial sum is exact anyway.
template <typename T>
void pyrDownRow(const T* src, int srcWidth, float* row, int width) {
  auto at = [&](int x) { return static_cast<float>(src[reflect101(x, srcWidth)]); };
  auto tap = [](float s0, float s1, float s2, float s3, float s4) {
    return s2 * 6.0f + ((s1 + s3) * 4.0f + (s0 + s4));
  };
  // Columns whose five taps lie inside the row: 2x - 2 >= 0 and 2x + 2 < srcWidth.
  const int first = std::min(1, width);
  const int last = std::clamp((srcWidth - 3) / 2 + 1, first, width);
  for (int x = 0; x < first; ++x) {
    row[x] = tap(at(2 * x - 2), at(2 * x - 1), at(2 * x), at(2 * x + 1), at(2 * x + 2));
  }
  for (int x = first; x < last; ++x) {
    const T* s = src + 2 * x;
    row[x] = tap(static_cast<float>(s[-2]), static_cast<float>(s[-1]), static_cast<float>(s[0]),
                 static_cast<float>(s[1]), static_cast<float>(s[2]));
  }
  for (int x = last; x < width; ++x) {
    row[x] = tap(at(2 * x - 2), at(2 * x - 1), at(2 * x), at(2 * x + 1), at(2 * x + 2));
  }
}

template <typename T>
void pyrDownImpl(const cv::Mat& src, cv::Mat& dst, float* ring) {
  const int w = dst.cols;
  // ring holds the horizontal pass of source rows sy, in slot (sy + 5) % 5
  // (sy from -2: reflected rows are rows too).
  int next = -2;  // the next source row to filter
  for (int y = 0; y < dst.rows; ++y) {
    for (; next <= 2 * y + 2; ++next) {
      const int sy = reflect101(next, src.rows);
      pyrDownRow(src.ptr<T>(sy), src.cols, ring + static_cast<std::ptrdiff_t>((next + 5) % 5) * w,
                 w);
    }
    const float* r[5];
    for (int k = 0; k < 5; ++k) {
      r[k] = ring + static_cast<std::ptrdiff_t>((2 * y - 2 + k + 5) % 5) * w;
    }
    float* out = dst.ptr<float>(y);
    constexpr float kScale = 1.0f / 256.0f;
    for (int x = 0; x < w; ++x) {
      out[x] =
          ((r[1][x] + r[3][x] + r[2][x]) * 4.0f + ((r[0][x] + r[4][x]) + (r[2][x] + r[2][x]))) *
          kScale;
    }
  }
}

std::string num(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%g", v);
  return buf;
}

// Median of values[0..n) (reorders them).
double medianOf(std::vector<double>& values, int n) {
  const auto mid = values.begin() + n / 2;
  std::nth_element(values.begin(), mid, values.begin() + n);
  double m = *mid;
  if (n % 2 == 0) m = 0.5 * (m + *std::max_element(values.begin(), mid));
  return m;
}

// Median shift over sorted[0..n): from `start`, repeatedly the median of the
// values within w of the centre, until it stays. *members: how many values
// the final window holds.
double medianShift(const std::vector<double>& sorted, int n, double start, double w, int* members) {
  double centre = start;
  *members = 0;
  for (int iter = 0; iter < 20; ++iter) {
    const auto lo = std::lower_bound(sorted.begin(), sorted.begin() + n, centre - w);
    const auto hi = std::upper_bound(sorted.begin(), sorted.begin() + n, centre + w);
    *members = static_cast<int>(hi - lo);
    if (*members == 0) break;
    const auto mid = lo + *members / 2;
    const double next = *members % 2 ? *mid : 0.5 * (*mid + *(mid - 1));
    if (std::abs(next - centre) < 1e-6) break;
    centre = next;
  }
  return centre;
}

// The 8 taps (offsets -3..4) that interpolate a signal at fraction f in
// [0, 1) past a sample: Lanczos-4, normalised to unit sum.
void lanczos4(double f, float* taps) {
  double w[8];
  double sum = 0.0;
  for (int i = 0; i < 8; ++i) {
    const double x = (i - 3) - f;
    if (std::abs(x) < 1e-9) {
      w[i] = 1.0;
    } else {
      const double px = CV_PI * x;
      w[i] = std::abs(x) < 4.0 ? 4.0 * std::sin(px) * std::sin(px / 4.0) / (px * px) : 0.0;
    }
    sum += w[i];
  }
  for (int i = 0; i < 8; ++i) taps[i] = static_cast<float>(w[i] / sum);
}

}  // namespace

bool pyrDownToFloat(const cv::Mat& src, cv::Mat& dst, std::span<float> rows) {
  if (src.empty() || dst.type() != CV_32FC1 || std::abs(dst.cols * 2 - src.cols) > 2 ||
      std::abs(dst.rows * 2 - src.rows) > 2 || dst.cols <= 0 || dst.rows <= 0 ||
      rows.size() < static_cast<std::size_t>(5 * dst.cols)) {
    return false;
  }
  switch (src.type()) {
    case CV_8UC1:
      pyrDownImpl<std::uint8_t>(src, dst, rows.data());
      return true;
    case CV_16UC1:
      pyrDownImpl<std::uint16_t>(src, dst, rows.data());
      return true;
    case CV_32FC1:
      pyrDownImpl<float>(src, dst, rows.data());
      return true;
    default:
      return false;
  }
}

bool separableFilter(const cv::Mat& src, std::span<const float> kx, std::span<const float> ky,
                     cv::Point anchor, cv::Point origin, cv::Mat& dst, std::span<float> rows) {
  const int w = dst.cols;
  const int h = dst.rows;
  const int nx = static_cast<int>(kx.size());
  const int ny = static_cast<int>(ky.size());
  if (src.type() != CV_32FC1 || dst.type() != CV_32FC1 || src.empty() || nx == 0 || ny == 0 ||
      rows.size() < static_cast<std::size_t>((h + ny - 1) * w)) {
    return false;
  }
  const int x0 = origin.x - anchor.x;  // source column of tap 0 for output column 0
  const bool inside = x0 >= 0 && x0 + w - 1 + nx - 1 < src.cols;
  for (int r = 0; r < h + ny - 1; ++r) {
    const int sy = std::clamp(origin.y - anchor.y + r, 0, src.rows - 1);
    const float* s = src.ptr<float>(sy);
    float* out = rows.data() + static_cast<std::ptrdiff_t>(r) * w;
    if (inside) {
      for (int x = 0; x < w; ++x) {
        const float* p = s + x0 + x;
        float acc = kx[0] * p[0];
        for (int i = 1; i < nx; ++i) acc += kx[static_cast<std::size_t>(i)] * p[i];
        out[x] = acc;
      }
    } else {
      for (int x = 0; x < w; ++x) {
        float acc = 0.0f;
        for (int i = 0; i < nx; ++i) {
          acc += kx[static_cast<std::size_t>(i)] * s[std::clamp(x0 + x + i, 0, src.cols - 1)];
        }
        out[x] = acc;
      }
    }
  }
  for (int y = 0; y < h; ++y) {
    float* out = dst.ptr<float>(y);
    const float* first = rows.data() + static_cast<std::ptrdiff_t>(y) * w;
    for (int x = 0; x < w; ++x) out[x] = ky[0] * first[x];
    for (int j = 1; j < ny; ++j) {
      const float k = ky[static_cast<std::size_t>(j)];
      const float* in = first + static_cast<std::ptrdiff_t>(j) * w;
      for (int x = 0; x < w; ++x) out[x] += k * in[x];
    }
  }
  return true;
}

Status validateTrackerOptions(const TrackerOptions& o) {
  auto bad = [](const char* key, const std::string& why) {
    return Status::error(std::string("tracker: field '") + key + "': " + why);
  };
  if (o.everyNFrames < 1) return bad("every_n_frames", "must be >= 1, got " + num(o.everyNFrames));
  if (o.downscale != 1 && o.downscale != 2 && o.downscale != 4) {
    return bad("downscale", "must be 1, 2 or 4, got " + num(o.downscale));
  }
  if (!(o.band > 0.0 && o.band <= 1.0)) return bad("band", "must be in (0, 1], got " + num(o.band));
  if (o.tileSize < 16 || o.tileSize > 256 || (o.tileSize & (o.tileSize - 1)) != 0) {
    return bad("tile_size", "must be a power of two in [16, 256], got " + num(o.tileSize));
  }
  if (!(o.minConfidence >= 0.0 && o.minConfidence < 1.0)) {
    return bad("min_confidence", "must be in [0, 1), got " + num(o.minConfidence));
  }
  if (!(o.minPeakRatio >= 0.0) || !std::isfinite(o.minPeakRatio)) {
    return bad("min_peak_ratio", "must be >= 0, got " + num(o.minPeakRatio));
  }
  if (!(o.minTexture >= 0.0) || !std::isfinite(o.minTexture)) {
    return bad("min_texture", "must be >= 0, got " + num(o.minTexture));
  }
  if (o.minTiles < 1) return bad("min_tiles", "must be >= 1, got " + num(o.minTiles));
  if (!(o.groundClusterPx > 0.0) || !std::isfinite(o.groundClusterPx)) {
    return bad("ground_cluster_px", "must be > 0, got " + num(o.groundClusterPx));
  }
  if (o.window < 1 || o.window > 101) {
    return bad("window", "must be in [1, 101], got " + num(o.window));
  }
  if (!(o.hampelK > 0.0) || !std::isfinite(o.hampelK)) {
    return bad("hampel_k", "must be > 0, got " + num(o.hampelK));
  }
  if (!(o.maxRatePxPerS > 0.0)) {
    return bad("max_rate_px_per_s", "must be > 0, got " + num(o.maxRatePxPerS));
  }
  if (!(o.maxClimbRateMps >= 0.0) || !std::isfinite(o.maxClimbRateMps)) {
    return bad("max_climb_rate_mps", "must be >= 0, got " + num(o.maxClimbRateMps));
  }
  if (!(o.focalBaselinePxM >= 0.0) || !std::isfinite(o.focalBaselinePxM)) {
    return bad("focal_baseline_px_m", "must be >= 0, got " + num(o.focalBaselinePxM));
  }
  if (!(o.predictIntervals >= 0.0 && o.predictIntervals <= 10.0)) {
    return bad("predict_intervals", "must be in [0, 10], got " + num(o.predictIntervals));
  }
  if (!(o.thresholdPx >= 0.0) || !std::isfinite(o.thresholdPx)) {
    return bad("threshold_px", "must be >= 0, got " + num(o.thresholdPx));
  }
  return Status::ok();
}

// --- DisparityFilter --------------------------------------------------------

namespace {
constexpr double kNoiseFloorPx = 0.02;  // least consistent step (px)
// Least spread of the window about its line (px): a window that fits its
// line to the noise (0.03 px) would call the curvature of a climb's turn
// (0.2-0.4 px off the line one measurement on) an outlier. Spikes from
// raised objects are a pixel or more.
constexpr double kSpreadFloorPx = 0.1;
constexpr int kLineMinSamples = 4;  // a line needs room for an outlier
}  // namespace

DisparityFilter::DisparityFilter(int window, double hampelK, double maxRatePxPerS,
                                 double maxClimbRateMps, double focalBaselinePxM)
    : ring_(static_cast<std::size_t>(std::max(window, 1))),
      scratch_(2 * ring_.size()),
      hampelK_(hampelK),
      maxRate_(maxRatePxPerS),
      maxClimb_(maxClimbRateMps),
      focalBaseline_(focalBaselinePxM) {}

void DisparityFilter::reset() {
  outlierSide_ = 0;
  taken_ = 0.0;
  takenNs_ = 0;
  count_ = 0;
  next_ = 0;
  ready_ = false;
  value_ = 0.0;
  trend_ = 0.0;
  intervalS_ = 0.0;
  lastNs_ = 0;
}

const DisparityFilter::Sample& DisparityFilter::at(int age) const {
  const int capacity = static_cast<int>(ring_.size());
  return ring_[static_cast<std::size_t>((next_ - 1 - age + 2 * capacity) % capacity)];
}

double DisparityFilter::rateLimitPxPerS(double d) const {
  if (maxClimb_ > 0.0 && focalBaseline_ > 0.0) return d * d * maxClimb_ / focalBaseline_;
  return maxRate_;
}

double DisparityFilter::predict(std::int64_t timestampNs) const {
  const double ahead =
      timestampNs > lastNs_ ? static_cast<double>(timestampNs - lastNs_) * 1e-9 : 0.0;
  return value_ + trend_ * ahead;
}

bool DisparityFilter::push(double d, std::int64_t timestampNs) {
  if (!std::isfinite(d)) return false;
  const int capacity = static_cast<int>(ring_.size());
  const std::int64_t previousNs = lastNs_;
  const bool hadPrevious = count_ > 0;
  ring_[static_cast<std::size_t>(next_)] = Sample{d, timestampNs, true};
  next_ = (next_ + 1) % capacity;
  count_ = std::min(count_ + 1, capacity);
  // Times relative to the newest measurement, in seconds.
  auto tau = [&](int age) { return static_cast<double>(at(age).t - timestampNs) * 1e-9; };

  // The line through the window: its value at the newest time (a) and slope.
  double a = 0.0;
  double slope = 0.0;
  if (count_ >= kLineMinSamples) {
    // Siegel's repeated median: per point the median slope to the others,
    // then the median of those (robust to almost half the window).
    double* inner = scratch_.data() + ring_.size();
    int points = 0;
    for (int i = 0; i < count_; ++i) {
      int pairs = 0;
      for (int j = 0; j < count_; ++j) {
        const double dt = tau(i) - tau(j);
        if (j != i && std::abs(dt) > 1e-9) inner[pairs++] = (at(i).d - at(j).d) / dt;
      }
      if (pairs > 0) {
        std::nth_element(inner, inner + pairs / 2, inner + pairs);
        double m = inner[pairs / 2];
        if (pairs % 2 == 0) m = 0.5 * (m + *std::max_element(inner, inner + pairs / 2));
        scratch_[static_cast<std::size_t>(points++)] = m;
      }
    }
    slope = points > 0 ? medianOf(scratch_, points) : 0.0;
    for (int i = 0; i < count_; ++i) {
      scratch_[static_cast<std::size_t>(i)] = at(i).d - slope * tau(i);
    }
    a = medianOf(scratch_, count_);
  } else {
    for (int i = 0; i < count_; ++i) scratch_[static_cast<std::size_t>(i)] = at(i).d;
    a = medianOf(scratch_, count_);
  }
  for (int i = 0; i < count_; ++i) {
    scratch_[static_cast<std::size_t>(i)] = std::abs(at(i).d - (a + slope * tau(i)));
  }
  const double sigma = 1.4826 * medianOf(scratch_, count_);
  // A floor on the spread: a window of near-identical values (MAD ~ 0) would
  // otherwise call every new value an outlier.
  const double limit = hampelK_ * std::max(sigma, kSpreadFloorPx);
  bool inlier = std::abs(d - a) <= limit;
  // Two outliers in a row on the same side of the line are the ground
  // turning (the top of a climb), not spikes: from the second on they are
  // taken, and the first with them.
  if (!inlier) {
    const int side = d > a ? 1 : -1;
    if (side == outlierSide_) {
      inlier = true;
      if (count_ >= 2)
        ring_[static_cast<std::size_t>((next_ - 2 + capacity) % capacity)].inlier = true;
    }
    outlierSide_ = side;
  } else {
    outlierSide_ = 0;
  }
  ring_[static_cast<std::size_t>((next_ - 1 + capacity) % capacity)].inlier = inlier;
  // An outlier is replaced by the window line's value at its time.
  const double target = inlier ? d : a;
  intervalS_ = hadPrevious && timestampNs > previousNs
                   ? static_cast<double>(timestampNs - previousNs) * 1e-9
                   : intervalS_;

  if (!ready_) {
    lastNs_ = timestampNs;
    if (count_ < std::min(3, capacity)) return inlier;
    ready_ = true;
    for (int i = 0; i < count_; ++i) scratch_[static_cast<std::size_t>(i)] = at(i).d;
    value_ = medianOf(scratch_, count_);
    trend_ = 0.0;
    taken_ = value_;
    takenNs_ = timestampNs;
    return inlier;
  }
  // The rate limit: how far the ground can have moved since the last
  // measurement taken. An outlier's replacement (the line's value) is no
  // measurement: after a turn the output may then move by as much as the
  // ground could have moved since, not one interval's worth.
  const double from = inlier ? taken_ : value_;
  const std::int64_t fromNs = inlier ? takenNs_ : lastNs_;
  const double dt = timestampNs > fromNs ? static_cast<double>(timestampNs - fromNs) * 1e-9 : 0.0;
  lastNs_ = std::max(lastNs_, timestampNs);
  const double rate = rateLimitPxPerS(std::max(from, target));
  const double step = rate * dt;
  value_ = from + std::clamp(target - from, -step, step);
  if (inlier) {
    taken_ = value_;
    takenNs_ = std::max(takenNs_, timestampNs);
  }

  // The trend, while the inliers of the window move consistently.
  trend_ = 0.0;
  if (count_ >= kLineMinSamples) {
    int sign = 0;
    int steps = 0;
    bool consistent = true;
    const Sample* newer = nullptr;
    for (int i = 0; i < count_ && consistent; ++i) {
      const Sample& s = at(i);
      if (!s.inlier) continue;
      if (newer != nullptr) {
        const double inc = newer->d - s.d;
        const int sg = inc > kNoiseFloorPx ? 1 : (inc < -kNoiseFloorPx ? -1 : 0);
        consistent = sg != 0 && (sign == 0 || sg == sign);
        sign = sg;
        ++steps;
      }
      newer = &s;
    }
    if (consistent && steps >= kLineMinSamples - 1) {
      trend_ = std::clamp(slope, -rateLimitPxPerS(value_), rateLimitPxPerS(value_));
    }
  }
  return inlier;
}

// --- DisparityTracker -------------------------------------------------------

// The forward (real to half-spectrum) and inverse plans of one n x n tile and
// the buffers they run on, all from fftwf_malloc (SIMD aligned, as the
// new-array execute functions require of every array they are given).
struct DisparityTracker::Fft {
  int n = 0;
  float* tileA = nullptr;  // n x n
  float* tileB = nullptr;
  float* corr = nullptr;
  fftwf_complex* specA = nullptr;  // n x (n / 2 + 1)
  fftwf_complex* specB = nullptr;
  fftwf_complex* cross = nullptr;
  fftwf_plan forward = nullptr;  // tileA -> specA (run on tileB -> specB too)
  fftwf_plan inverse = nullptr;  // cross -> corr (overwrites cross)
};

void DisparityTracker::FftDeleter::operator()(Fft* fft) const {
  if (fft == nullptr) return;
  {
    std::lock_guard<std::mutex> lock(fftwPlannerMutex());
    if (fft->forward != nullptr) fftwf_destroy_plan(fft->forward);
    if (fft->inverse != nullptr) fftwf_destroy_plan(fft->inverse);
  }
  fftwf_free(fft->tileA);
  fftwf_free(fft->tileB);
  fftwf_free(fft->corr);
  fftwf_free(fft->specA);
  fftwf_free(fft->specB);
  fftwf_free(fft->cross);
  delete fft;
}

std::unique_ptr<DisparityTracker::Fft, DisparityTracker::FftDeleter> DisparityTracker::makeFft(
    int n) {
  std::unique_ptr<Fft, FftDeleter> fft(new Fft);
  fft->n = n;
  const auto real = static_cast<std::size_t>(n) * static_cast<std::size_t>(n);
  const auto half = static_cast<std::size_t>(n) * static_cast<std::size_t>(n / 2 + 1);
  fft->tileA = fftwf_alloc_real(real);
  fft->tileB = fftwf_alloc_real(real);
  fft->corr = fftwf_alloc_real(real);
  fft->specA = fftwf_alloc_complex(half);
  fft->specB = fftwf_alloc_complex(half);
  fft->cross = fftwf_alloc_complex(half);
  if (fft->tileA == nullptr || fft->tileB == nullptr || fft->corr == nullptr ||
      fft->specA == nullptr || fft->specB == nullptr || fft->cross == nullptr) {
    return nullptr;
  }
  std::fill(fft->tileA, fft->tileA + real, 0.0f);
  std::fill(fft->tileB, fft->tileB + real, 0.0f);
  std::fill(fft->corr, fft->corr + real, 0.0f);
  std::lock_guard<std::mutex> lock(fftwPlannerMutex());
  // FFTW_ESTIMATE: the planner does not run (or overwrite) the arrays.
  fft->forward = fftwf_plan_dft_r2c_2d(n, n, fft->tileA, fft->specA, FFTW_ESTIMATE);
  fft->inverse = fftwf_plan_dft_c2r_2d(n, n, fft->cross, fft->corr, FFTW_ESTIMATE);
  if (fft->forward == nullptr || fft->inverse == nullptr) return nullptr;
  return fft;
}

Result<DisparityTracker> DisparityTracker::create(const TrackerOptions& options, cv::Size imageSize,
                                                  int imageType, cv::Vec2d shiftPerPixel,
                                                  double initialDisparityPx) {
  if (Status s = validateTrackerOptions(options); !s) return s;
  if (imageType != CV_8UC1 && imageType != CV_16UC1) {
    return Status::error("disparity tracker: images must be 8- or 16-bit single channel");
  }
  const int k = options.downscale;
  const int margin = options.tileSize / 4;
  if (imageSize.width / k < options.tileSize + 2 * margin ||
      imageSize.height / k < options.tileSize + 2 * margin) {
    return Status::error("disparity tracker: image " + std::to_string(imageSize.width) + "x" +
                         std::to_string(imageSize.height) + " too small for tile_size " +
                         std::to_string(options.tileSize) + " at downscale " + std::to_string(k));
  }
  if (!(cv::norm(shiftPerPixel) > 1e-9)) {
    return Status::error("disparity tracker: camera has no baseline to the reference");
  }
  if (!std::isfinite(initialDisparityPx)) {
    return Status::error("disparity tracker: initial disparity is not finite");
  }
  auto fft = makeFft(options.tileSize);
  if (fft == nullptr) {
    return Status::error("disparity tracker: no FFTW plan for tile_size " +
                         std::to_string(options.tileSize));
  }
  return DisparityTracker(options, imageSize, imageType, shiftPerPixel, initialDisparityPx,
                          std::move(fft));
}

DisparityTracker::DisparityTracker(const TrackerOptions& options, cv::Size imageSize, int imageType,
                                   cv::Vec2d shiftPerPixel, double initialDisparityPx,
                                   std::unique_ptr<Fft, FftDeleter> fft)
    : options_(options),
      imageSize_(imageSize),
      imageType_(imageType),
      direction_(shiftPerPixel / cv::norm(shiftPerPixel)),
      perPixel_(cv::norm(shiftPerPixel)),
      filter_(options.window, options.hampelK, options.maxRatePxPerS, options.maxClimbRateMps,
              options.focalBaselinePxM),
      requested_(initialDisparityPx),
      fft_(std::move(fft)) {
  const int k = options.downscale;
  const int t = options.tileSize;
  const cv::Size small(imageSize.width / k, imageSize.height / k);
  if (k == 4) {
    halfRef_.create(imageSize.height / 2, imageSize.width / 2, CV_32F);
    halfOther_.create(imageSize.height / 2, imageSize.width / 2, CV_32F);
  }
  bandRef_.create(small, CV_32F);
  bandOther_.create(small, CV_32F);
  cv::createHanningWindow(hann_, cv::Size(t, t), CV_32F);
  shifted_.create(t, t, CV_32F);
  pyramidRows_.resize(static_cast<std::size_t>(5 * (imageSize.width / 2 + 1)));
  filterRows_.resize(static_cast<std::size_t>((t + kLanczosTaps - 1) * t));
  const int margin = t / 4;
  const std::size_t maxTiles = static_cast<std::size_t>(((small.width - 2 * margin) / t) *
                                                        ((small.height - 2 * margin) / t));
  values_.resize(maxTiles);
  scratch_.resize(maxTiles);
  energies_.resize(maxTiles);
  centres_.resize(maxTiles);
}

void DisparityTracker::reset(double disparityPx) {
  filter_.reset();
  requested_ = disparityPx;
}

void DisparityTracker::observeSwapLatency(std::int64_t latencyNs) {
  if (latencyNs < 0) return;  // a set older than the measurement: not this request's
  latenciesS_[latencyNext_] = static_cast<double>(latencyNs) * 1e-9;
  latencyNext_ = (latencyNext_ + 1) % kLatencyWindow;
  latencyCount_ = std::min(latencyCount_ + 1, kLatencyWindow);
}

double DisparityTracker::swapLatencyS() const {
  if (latencyCount_ == 0) return -1.0;
  // Insertion sort of at most kLatencyWindow values.
  std::array<double, kLatencyWindow> sorted{};
  const std::size_t n = latencyCount_;
  for (std::size_t i = 0; i < n; ++i) {
    std::size_t j = i;
    for (; j > 0 && sorted[j - 1] > latenciesS_[i]; --j) sorted[j] = sorted[j - 1];
    sorted[j] = latenciesS_[i];
  }
  return n % 2 == 1 ? sorted[n / 2] : 0.5 * (sorted[n / 2 - 1] + sorted[n / 2]);
}

double DisparityTracker::horizonS() const {
  const double interval = filter_.intervalS();
  const double perSet = interval / options_.everyNFrames;
  // The maps come into use latency after the measured set and stay in use for
  // the sets up to the one the next request's maps replace: one measuring
  // interval of sets, the first of them at `latency`.
  const double latency = latencyCount_ > 0 ? swapLatencyS() : perSet;
  return latency + options_.predictIntervals * (interval - perSet);
}

// Phase correlation of two tiles: the shift s with b(x) ~ a(x - s), from the
// peak of the inverse transform of the whitened cross-power spectrum, located
// to sub-pixel by the 3x3 centroid around it. *energy: the correlation mass in
// that 3x3 (1 for a perfect match); *peakRatio: the peak's height over the
// standard deviation of the surface outside the 5x5 around it (about 4-5 for
// unrelated tiles, tens for a match).
cv::Point2d DisparityTracker::phaseCorrelate(const cv::Mat& a, const cv::Mat& b, double* energy,
                                             double* peakRatio) {
  Fft& f = *fft_;
  const int n = f.n;
  const cv::Mat corr(n, n, CV_32F, f.corr);  // a header on the FFT's buffer
  // Mean removed, then the Hann window, in float. (Not cv::subtract with a
  // Scalar: on a continuous tile it allocates its scalar block.)
  auto windowed = [&](const cv::Mat& in, float* out) {
    const auto mean = static_cast<float>(cv::mean(in)[0]);
    for (int y = 0; y < n; ++y) {
      const float* src = in.ptr<float>(y);
      const float* w = hann_.ptr<float>(y);
      float* dst = out + static_cast<std::ptrdiff_t>(y) * n;
      for (int x = 0; x < n; ++x) dst[x] = (src[x] - mean) * w[x];
    }
  };
  windowed(a, f.tileA);
  windowed(b, f.tileB);
  fftwf_execute_dft_r2c(f.forward, f.tileA, f.specA);
  fftwf_execute_dft_r2c(f.forward, f.tileB, f.specB);
  // B · conj(A), whitened, over the half spectrum (the other half is its
  // conjugate mirror: the inverse of a real signal's spectrum), and the
  // inverse's 1 / n² folded in.
  const float scale = 1.0f / static_cast<float>(n * n);
  const int bins = n * (n / 2 + 1);
  for (int i = 0; i < bins; ++i) {
    const float ar = f.specA[i][0], ai = f.specA[i][1];
    const float br = f.specB[i][0], bi = f.specB[i][1];
    const float re = br * ar + bi * ai;
    const float im = bi * ar - br * ai;
    const float m = std::sqrt(re * re + im * im);
    const float g = m > 1e-12f ? scale / m : 0.0f;
    f.cross[i][0] = re * g;
    f.cross[i][1] = im * g;
  }
  fftwf_execute_dft_c2r(f.inverse, f.cross, f.corr);
  cv::Point peak;
  double peakValue = 0.0;
  cv::minMaxLoc(corr, nullptr, &peakValue, nullptr, &peak);
  double side = 0.0, side2 = 0.0;
  int sideCount = 0;
  for (int y = 0; y < n; ++y) {
    const int dy = std::min((y - peak.y + n) % n, (peak.y - y + n) % n);
    const float* row = corr.ptr<float>(y);
    for (int x = 0; x < n; ++x) {
      const int dx = std::min((x - peak.x + n) % n, (peak.x - x + n) % n);
      if (dx <= 2 && dy <= 2) continue;
      side += row[x];
      side2 += static_cast<double>(row[x]) * row[x];
      ++sideCount;
    }
  }
  const double sideMean = side / sideCount;
  const double sideSd = std::sqrt(std::max(side2 / sideCount - sideMean * sideMean, 1e-18));
  *peakRatio = (peakValue - sideMean) / sideSd;
  double sum = 0.0, sx = 0.0, sy = 0.0;
  for (int dy = -1; dy <= 1; ++dy) {
    const int yy = (peak.y + dy + n) % n;
    for (int dx = -1; dx <= 1; ++dx) {
      const int xx = (peak.x + dx + n) % n;
      const double v = std::max(0.0f, corr.at<float>(yy, xx));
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

bool DisparityTracker::correlate(const cv::Mat& ref, const cv::Mat& other, cv::Point tl,
                                 cv::Point2d* shift, double* energy) {
  const int t = options_.tileSize;
  const int margin = t / 4;
  const cv::Rect tile(tl, cv::Size(t, t));
  const cv::Mat a = ref(tile);
  const cv::Mat b = other(tile);
  cv::Scalar mean, sdA, sdB;
  cv::meanStdDev(a, mean, sdA);
  cv::meanStdDev(b, mean, sdB);
  if (sdA[0] < options_.minTexture || sdB[0] < options_.minTexture) return false;

  double ratio = 0.0;
  cv::Point2d s = phaseCorrelate(a, b, energy, &ratio);
  for (int pass = 0; pass < kRefinements; ++pass) {
    if (std::abs(s.x) > margin - 5 || std::abs(s.y) > margin - 5) break;
    // shifted(x) = other(x + s): what `other` looks like with the shift
    // undone, by a separable Lanczos-4 filter for the fractional part and an
    // integer offset of the window for the rest.
    // Only the t x t window at the integer offset is filtered; its taps stay
    // within the margin, inside `other`.
    const double ix = std::floor(s.x);
    const double iy = std::floor(s.y);
    lanczos4(s.x - ix, kernelX_.data());
    lanczos4(s.y - iy, kernelY_.data());
    separableFilter(other, kernelX_, kernelY_, cv::Point(kLanczosAnchor, kLanczosAnchor),
                    cv::Point(tl.x + static_cast<int>(ix), tl.y + static_cast<int>(iy)), shifted_,
                    filterRows_);
    s += phaseCorrelate(a, shifted_, energy, &ratio);
  }
  *shift = s;
  return *energy >= options_.minConfidence && ratio >= options_.minPeakRatio;
}

DisparityMeasurement DisparityTracker::measure(const cv::Mat& reference, const cv::Mat& other,
                                               cv::Rect overlap, double disparityInUsePx) {
  DisparityMeasurement out;
  if (reference.size() != imageSize_ || other.size() != imageSize_ ||
      reference.type() != imageType_ || other.type() != imageType_ ||
      !std::isfinite(disparityInUsePx)) {
    return out;
  }
  const int k = options_.downscale;
  const int t = options_.tileSize;
  const int margin = t / 4;
  overlap &= cv::Rect(cv::Point(0, 0), imageSize_);
  const int bandRows = static_cast<int>(std::lround(overlap.height * options_.band));
  cv::Rect roi(overlap.x, overlap.y + (overlap.height - bandRows) / 2, overlap.width, bandRows);
  roi.width -= roi.width % k;
  roi.height -= roi.height % k;
  const cv::Size small(roi.width / k, roi.height / k);
  const int nx = (small.width - 2 * margin) / t;
  const int ny = (small.height - 2 * margin) / t;
  out.disparityPx = disparityInUsePx;
  if (nx <= 0 || ny <= 0) return out;

  const cv::Rect smallRect(cv::Point(0, 0), small);
  cv::Mat ref = bandRef_(smallRect);
  cv::Mat oth = bandOther_(smallRect);
  // The pyramid in float: rounding the smoothed copy to the input depth would
  // add quantisation noise to faint texture. (pyrDownToFloat of the integer
  // image is exactly cv::pyrDown of its float copy.)
  if (k == 1) {
    reference(roi).convertTo(ref, CV_32F);
    other(roi).convertTo(oth, CV_32F);
  } else if (k == 2) {
    pyrDownToFloat(reference(roi), ref, pyramidRows_);
    pyrDownToFloat(other(roi), oth, pyramidRows_);
  } else {
    const cv::Rect halfRect(0, 0, roi.width / 2, roi.height / 2);
    cv::Mat halfR = halfRef_(halfRect);
    cv::Mat halfO = halfOther_(halfRect);
    pyrDownToFloat(reference(roi), halfR, pyramidRows_);
    pyrDownToFloat(other(roi), halfO, pyramidRows_);
    pyrDownToFloat(halfR, ref, pyramidRows_);
    pyrDownToFloat(halfO, oth, pyramidRows_);
  }

  // Lay the tile grid centred, keeping `margin` free on every side for the
  // resampling of the refinement passes.
  const int x0 = (small.width - nx * t) / 2;
  const int y0 = (small.height - ny * t) / 2;
  int n = 0;
  for (int j = 0; j < ny; ++j) {
    for (int i = 0; i < nx; ++i) {
      const cv::Point tl(x0 + i * t, y0 + j * t);
      cv::Point2d s;
      double energy = 0.0;
      ++out.tiles;
      if (!correlate(ref, oth, tl, &s, &energy)) continue;
      // The other camera's content moved by s (measuring scale); in full
      // resolution that is (d_in_use - d_true) · shiftPerPixel.
      const double along = (s.x * direction_[0] + s.y * direction_[1]) * k;
      const auto u = static_cast<std::size_t>(n);
      values_[u] = -along / perPixel_;
      energies_[u] = energy;
      // pyrDown's pixel x sits on the source's pixel k·x.
      centres_[u] =
          cv::Point2d(roi.x + (tl.x + 0.5 * (t - 1)) * k, roi.y + (tl.y + 0.5 * (t - 1)) * k);
      ++n;
    }
  }
  out.confidentTiles = n;
  if (n == 0) return out;
  std::copy(energies_.begin(), energies_.begin() + n, scratch_.begin());
  out.confidence = medianOf(scratch_, n);

  // Ground: the lowest dense cluster (see the header). The median shift
  // from the lower quartile; then, in case raised objects hold more than
  // three quarters of the tiles, from the 5th to the 20th percentiles: a
  // cluster whose centre lies more than one cluster width below the
  // quartile's and that holds at least kGroundShare of the tiles is the
  // ground (the lowest such one).
  std::copy(values_.begin(), values_.begin() + n, scratch_.begin());
  std::sort(scratch_.begin(), scratch_.begin() + n);
  const double w = options_.groundClusterPx;
  auto percentile = [&](int p) { return scratch_[static_cast<std::size_t>((n - 1) * p / 100)]; };
  int members = 0;
  double centre = medianShift(scratch_, n, percentile(25), w, &members);
  constexpr double kGroundShare = 0.1;
  const int dense = std::max(options_.minTiles, static_cast<int>(std::ceil(kGroundShare * n)));
  const double quartileCentre = centre;
  for (int p = 5; p < 25; p += 5) {
    int m = 0;
    const double c = medianShift(scratch_, n, percentile(p), w, &m);
    if (m >= dense && c < quartileCentre - w && c < centre) {
      centre = c;
      members = m;
    }
  }
  out.groundTiles = members;
  if (members < options_.minTiles) return out;
  out.valid = true;
  out.residualPx = centre;
  out.disparityPx = disparityInUsePx + centre;

  if (options_.fitPlane) {
    // Least squares over the ground tiles, then once more without the tiles
    // that the first plane puts outside the cluster width.
    DisparityPlane plane;
    double cx = 0.0, cy = 0.0;
    for (int i = 0; i < n; ++i) {
      cx += centres_[static_cast<std::size_t>(i)].x;
      cy += centres_[static_cast<std::size_t>(i)].y;
    }
    cx /= n;
    cy /= n;
    for (int pass = 0; pass < 2; ++pass) {
      cv::Matx33d ata = cv::Matx33d::zeros();
      cv::Vec3d atb(0, 0, 0);
      int used = 0;
      for (int i = 0; i < n; ++i) {
        const auto u = static_cast<std::size_t>(i);
        const double predicted =
            pass == 0 ? centre : plane.at(centres_[u].x, centres_[u].y) - disparityInUsePx;
        if (std::abs(values_[u] - predicted) > w) continue;
        const cv::Vec3d row(1.0, centres_[u].x - cx, centres_[u].y - cy);
        ata += row * row.t();
        atb += row * values_[u];
        ++used;
      }
      if (used < 3) break;
      // A band of one tile row (or column) cannot see that slope: keep it 0.
      for (int a = 1; a < 3; ++a) {
        if (ata(a, a) < ata(0, 0)) {  // spread of tile centres under 1 px
          for (int b = 0; b < 3; ++b) ata(a, b) = ata(b, a) = 0.0;
          ata(a, a) = 1.0;
          atb[a] = 0.0;
        }
      }
      cv::Vec3d x;
      if (!cv::solve(ata, atb, x, cv::DECOMP_CHOLESKY)) break;
      plane.b = x[1];
      plane.c = x[2];
      plane.a = disparityInUsePx + x[0] - x[1] * cx - x[2] * cy;
      plane.valid = true;
    }
    out.plane = plane;
  }
  return out;
}

DisparityTracker::Update DisparityTracker::update(const cv::Mat& reference, const cv::Mat& other,
                                                  cv::Rect overlap, double disparityInUsePx,
                                                  std::int64_t timestampNs) {
  Update u;
  u.measurement = measure(reference, other, overlap, disparityInUsePx);
  if (u.measurement.valid) u.inlier = filter_.push(u.measurement.disparityPx, timestampNs);
  u.filterReady = filter_.ready();
  u.trendPxPerS = filter_.trendPxPerS();
  u.filteredPx = filter_.value() + u.trendPxPerS * horizonS();
  if (u.filterReady && std::abs(u.filteredPx - requested_) > options_.thresholdPx) {
    requested_ = u.filteredPx;
    u.changed = true;
  }
  u.newDisparityPx = requested_;
  return u;
}

}  // namespace alignd
