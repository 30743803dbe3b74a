#pragma once

#include <array>

#include <cstdint>
#include <memory>
#include <span>
#include <vector>

#include <opencv2/core.hpp>

#include "daemon/core/status.h"

namespace alignd {

// Options of the disparity tracker (config section `tracker:`; the keys are
// the snake_case form of the names).
struct TrackerOptions {
  int everyNFrames = 2;          // measure on every Nth frame set (due())
  int downscale = 2;             // 1, 2 or 4: measure on a copy shrunk by this factor (pyrDown)
  double band = 0.6;             // fraction (0, 1] of the valid overlap's height used, centred
  int tileSize = 64;             // tile side at the measuring scale (16..256, a power of two)
  double minConfidence = 0.12;   // per-tile phase-correlation peak energy in [0, 1]
  double minPeakRatio = 8.0;     // per-tile peak over the correlation surface's spread
  double minTexture = 1.5;       // per-tile intensity standard deviation (input DN)
  int minTiles = 4;              // fewer ground tiles than this: the estimate is rejected
  double groundClusterPx = 0.5;  // half width of the ground cluster (full-resolution px)
  int window = 5;                // Hampel window (estimates)
  double hampelK = 3.0;          // Hampel rejection, in robust standard deviations
  double maxRatePxPerS = 5.0;    // rate limit when the climb rate cannot be converted (below)
  // Rate limit from the physics: d = f·B/Z moves at |dd/dt| = d²·|dZ/dt| / (f·B),
  // so with focalBaselinePxM (f·B, px·m) known the limit is d²·maxClimbRateMps/(f·B)
  // at the current disparity; 0 in either field: maxRatePxPerS.
  double maxClimbRateMps = 20.0;  // fastest climb or descent of the platform (m/s)
  double focalBaselinePxM = 0.0;  // f·B of the camera pair; set by the owner from the
                                  // calibration (RigAligner::disparityForAltitude(1)), not config
  // The disparity asked for is the filter's trend predicted to when the new
  // maps come into use — the measured swap latency (observeSwapLatency: from
  // the measured set to the first set aligned with the maps it asked for,
  // in the sets' own time, so a backlog counts; one set until one is
  // measured) — plus this many times the span of the sets they are then used
  // for after the first (a measuring interval less one set): 0.5 aims at the
  // middle of the maps' time in use, 0 at their first set.
  double predictIntervals = 0.5;
  double thresholdPx = 0.1;  // report a new disparity when the filter moved this far
  bool fitPlane = false;     // also fit d(x, y) = a + b·x + c·y over the ground tiles
};

// Checks ranges; the error names the field (config key) and the reason.
Status validateTrackerOptions(const TrackerOptions& options);

// d(x, y) = a + b·x + c·y in full-resolution rectified pixels (x, y from the
// image's top-left corner).
struct DisparityPlane {
  double a = 0.0;
  double b = 0.0;
  double c = 0.0;
  bool valid = false;
  double at(double x, double y) const { return a + b * x + c * y; }
};

// One measurement from one aligned pair.
struct DisparityMeasurement {
  bool valid = false;        // false: too few confident, textured ground tiles
  double residualPx = 0.0;   // true ground disparity minus the disparity in use
  double disparityPx = 0.0;  // disparity in use + residual
  int tiles = 0;             // tiles laid out
  int confidentTiles = 0;    // tiles that passed the texture and confidence tests
  int groundTiles = 0;       // confident tiles in the ground cluster
  double confidence = 0.0;   // median peak energy of the confident tiles
  DisparityPlane plane;      // absolute disparity; valid only with fitPlane
};

// Robust time filter of disparity measurements, aware of a trend (climb,
// descent). With at least four measurements in the window it fits a robust
// line d(t) = a + s·t to the last `window` measurements (Siegel's repeated
// median: s the median over the points of each point's median slope to the
// others, a the median of the intercepts) and runs a Hampel test on the
// residuals of that line: a measurement further than hampelK robust
// standard deviations (1.4826 · median |residual|, at least 0.1 px: the
// curvature of a climb's turn is not an outlier, a raised object's spike of a
// pixel or more is) from the line is an outlier and replaced by the line's
// value at its time; two outliers in a row on the same side of the line are
// a turn of the ground, not spikes, and are taken from the second on.
// Residuals of a line, not of the window's median, so
// a climb is not taken for a run of outliers and an outlier during a climb is still caught. With
// fewer measurements (or window < 4) the line is the window's median (a plain Hampel filter): three
// points cannot tell a step from a ramp.
//
// The output then moves towards that value by at most the rate limit · dt
// (rateLimitPxPerS(): from the platform's climb rate, see TrackerOptions),
// dt counted from the last measurement taken: an outlier's replacement is no
// measurement, so after it the output may catch up with the ground.
// The trend s is used for prediction only while the window's inliers move
// consistently (every step between successive inliers larger than 0.02 px
// and of one sign): a step in the ground height (a roof) is not extrapolated
// into an overshoot, a ramp is. States: acquiring (fewer than min(3, window)
// measurements: no output) -> tracking (the first output is the median of
// the measurements so far, not rate limited). Allocates only at
// construction.
//
// Thread safety: none; one thread owns it.
class DisparityFilter {
 public:
  // maxClimbRateMps, focalBaselinePxM: the physics rate limit (both > 0),
  // else the constant maxRatePxPerS.
  DisparityFilter(int window, double hampelK, double maxRatePxPerS, double maxClimbRateMps = 0.0,
                  double focalBaselinePxM = 0.0);

  // Adds a measurement taken at timestampNs (monotonic; a non-increasing
  // timestamp allows no movement). Returns true if it was an inlier.
  bool push(double disparityPx, std::int64_t timestampNs);
  bool ready() const { return ready_; }
  double value() const { return value_; }  // at the last measurement; valid once ready()
  // The trend (px/s) while the window moves consistently, else 0; bounded
  // by the rate limit.
  double trendPxPerS() const { return trend_; }
  // The time between the last two measurements (s), 0 before the second.
  double intervalS() const { return intervalS_; }
  // value() extrapolated along the trend to timestampNs (not before the
  // last measurement).
  double predict(std::int64_t timestampNs) const;
  // The most the disparity can move per second at disparity d.
  double rateLimitPxPerS(double d) const;
  void reset();

 private:
  struct Sample {
    double d = 0.0;
    std::int64_t t = 0;
    bool inlier = true;
  };
  const Sample& at(int age) const;  // 0 = newest
  std::vector<Sample> ring_;
  std::vector<double> scratch_;  // 2 · window: per-point slopes and their median slopes
  int count_ = 0;
  int next_ = 0;
  double hampelK_;
  double maxRate_;
  double maxClimb_;
  double focalBaseline_;
  bool ready_ = false;
  double value_ = 0.0;
  double trend_ = 0.0;
  double intervalS_ = 0.0;
  std::int64_t lastNs_ = 0;
  int outlierSide_ = 0;  // side of the line of the last measurement, if an outlier
  double taken_ = 0.0;   // the output at the last measurement taken (an inlier)
  std::int64_t takenNs_ = 0;
};

// Measures the disparity of the ground between the reference camera and one
// other camera from their aligned (rectified, shifted) images, filters it
// over time and says when the maps should be rebuilt with a new disparity.
//
// Method: the valid overlap (cropped to a centred band of rows) is shrunk by
// `downscale` (Gaussian pyramid: little aliasing, which would bias the
// shift) and cut into tiles. Per tile, a Hann-windowed phase correlation
// gives the shift between the two images, refined twice by resampling the
// other tile at the estimate (Lanczos-4, exact float weights) and
// correlating again, so the
// estimate converges on the shift instead of keeping phase correlation's
// sub-pixel bias. Tiles with little texture or a weak correlation peak are
// dropped. The shift, along the camera's baseline direction, is the residual
// disparity d_true - d_in_use.
//
// Ground, not trees: anything raised is closer to the cameras and so has a
// LARGER disparity; errors of the method are symmetric. The ground is
// therefore the lowest dense cluster of tile values, found by a median shift
// started at the lower quartile: repeatedly take the median of the tiles
// within groundClusterPx of the current centre. A plain median of all tiles
// is pulled up by any fraction of raised tiles (and follows them once they
// are more than half); a low quantile alone is pulled down by the ground
// tiles' own spread. The median shift has neither bias while the ground holds
// more than about a quarter of the tiles. Where raised objects hold more (a
// tree filling most of the frame), median shifts from lower percentiles
// (5th to 20th) find the ground below them: a cluster whose centre lies
// more than groundClusterPx below the quartile's (the median shift from the
// quartile then never reached it) holding at least a tenth of the tiles (and
// minTiles) is taken, the lowest such one. (Two widths missed a 10-20 m tree
// seen from 120 m, 1-2.5 px above the ground, filling 65 % of the frame.)
//
// measure() and update() allocate nothing: buffers are sized at create() for
// the largest overlap (the image size), the DFTs are FFTW plans made at
// create() for the tile size on buffers the tracker owns (transfer full), and
// the pyramid and the resampling filter are the allocation-free functions
// below, not OpenCV's (whose pyrDown, sepFilter2D and dft allocate per call).
//
// Thread safety: none; one thread owns it (the tracker runs off the frame
// path, on a copy or on frames it borrows for the duration of update()).
// Trackers may be created and destroyed on any threads at once: FFTW's
// planner, which is not thread safe, is serialised by one process-wide mutex.
// Move-only.
class DisparityTracker {
 public:
  DisparityTracker(DisparityTracker&&) noexcept = default;
  DisparityTracker& operator=(DisparityTracker&&) noexcept = default;
  DisparityTracker(const DisparityTracker&) = delete;
  DisparityTracker& operator=(const DisparityTracker&) = delete;
  ~DisparityTracker() = default;

  // imageSize/imageType: of the aligned images (CV_8UC1 or CV_16UC1).
  // shiftPerPixel: RigAligner::shiftPerPixel(camera), the direction in which
  // the camera's principal point moves per pixel of disparity.
  // initialDisparityPx: the disparity the maps start with.
  static Result<DisparityTracker> create(const TrackerOptions& options, cv::Size imageSize,
                                         int imageType, cv::Vec2d shiftPerPixel,
                                         double initialDisparityPx);

  // True on the frame sets the tracker wants to see (every Nth sequence).
  bool due(std::uint64_t sequence) const {
    return sequence % static_cast<std::uint64_t>(options_.everyNFrames) == 0;
  }

  // One measurement, no filtering. reference/other: the aligned images of
  // the reference and the other camera, made with maps at
  // disparityInUsePx; overlap: the maps' valid overlap. Invalid (valid ==
  // false) if the images do not match create()'s size and type.
  DisparityMeasurement measure(const cv::Mat& reference, const cv::Mat& other, cv::Rect overlap,
                               double disparityInUsePx);

  struct Update {
    DisparityMeasurement measurement;
    bool inlier = false;       // the filter kept the measurement
    bool filterReady = false;  // filteredPx is meaningful
    // The filtered disparity predicted along the trend horizonS() past this
    // measurement.
    double filteredPx = 0.0;
    double trendPxPerS = 0.0;     // the filter's trend (0: none)
    bool changed = false;         // rebuild the maps with newDisparityPx
    double newDisparityPx = 0.0;  // the disparity to use (== requested())
  };
  // measure() + filter + threshold. changed is true when the filtered value
  // is more than thresholdPx away from the last requested disparity; the
  // request then becomes the filtered value.
  Update update(const cv::Mat& reference, const cv::Mat& other, cv::Rect overlap,
                double disparityInUsePx, std::int64_t timestampNs);

  // The disparity last asked for (initially initialDisparityPx).
  double requested() const { return requested_; }
  // How long after its measured set a request's maps came into use (ns of
  // the sets' timestamps). The median of the last kLatencyWindow is used.
  void observeSwapLatency(std::int64_t latencyNs);
  static constexpr std::size_t kLatencyWindow = 5;
  // How far past a measurement the request aims (s): the swap latency (its
  // median, or one set while none was observed) plus predictIntervals times
  // a measuring interval less one set.
  double horizonS() const;
  // The median observed swap latency (s), or -1 while none was observed.
  double swapLatencyS() const;
  // Forget history (e.g. after the disparity source changed), start at d.
  void reset(double disparityPx);
  const TrackerOptions& options() const { return options_; }

  // One Hann-windowed phase correlation of two tile_size x tile_size CV_32F
  // tiles (views allowed): the shift s with b(x) ~ a(x - s), *energy the
  // correlation mass of the 3x3 around the peak, *peakRatio the peak over the
  // spread of the rest of the surface. The step measure() repeats per tile;
  // public for its tests.
  cv::Point2d phaseCorrelate(const cv::Mat& a, const cv::Mat& b, double* energy, double* peakRatio);

 private:
  struct Fft;  // FFTW plans and their buffers
  struct FftDeleter {
    void operator()(Fft* fft) const;
  };
  DisparityTracker(const TrackerOptions& options, cv::Size imageSize, int imageType,
                   cv::Vec2d shiftPerPixel, double initialDisparityPx,
                   std::unique_ptr<Fft, FftDeleter> fft);
  static std::unique_ptr<Fft, FftDeleter> makeFft(int n);
  // Shift (x, y) of `other` against `reference` within one tile, in pixels of
  // the measuring scale, with its peak energy. False if not confident.
  bool correlate(const cv::Mat& ref, const cv::Mat& other, cv::Point tl, cv::Point2d* shift,
                 double* energy);

  TrackerOptions options_;
  cv::Size imageSize_;
  int imageType_;
  cv::Vec2d direction_;  // unit baseline direction
  double perPixel_;      // |shiftPerPixel|
  DisparityFilter filter_;
  double requested_;
  std::array<double, kLatencyWindow> latenciesS_{};
  std::size_t latencyCount_ = 0;
  std::size_t latencyNext_ = 0;

  // Pre-sized work buffers.
  cv::Mat halfRef_, halfOther_;     // CV_32F, imageSize / 2 (downscale 4 only)
  cv::Mat bandRef_, bandOther_;     // CV_32F, imageSize / downscale
  cv::Mat hann_;                    // tile x tile CV_32F
  cv::Mat shifted_;                 // tile x tile CV_32F: `other` resampled
  std::array<float, 8> kernelX_{};  // Lanczos-4 taps
  std::array<float, 8> kernelY_{};
  std::vector<float> pyramidRows_;        // pyrDownToFloat's 5 rows
  std::vector<float> filterRows_;         // separableFilter's rows
  std::unique_ptr<Fft, FftDeleter> fft_;  // never null
  std::vector<double> values_, scratch_, energies_;
  std::vector<cv::Point2d> centres_;
};

// The allocation-free building blocks of DisparityTracker::measure(),
// public for their tests.

// cv::pyrDown (5x5 Gaussian [1 4 6 4 1]^2 / 256, BORDER_REFLECT_101) of a
// CV_8UC1, CV_16UC1 or CV_32FC1 image into dst, a CV_32FC1 image sized as
// cv::pyrDown allows (|2 dst - src| <= 2 in each dimension, e.g.
// ((w + 1) / 2, (h + 1) / 2)). rows: scratch of at least 5 * dst.cols floats.
// From 8- or 16-bit input every sum is an integer below 2^24, so the result is
// exactly cv::pyrDown of the image converted to float, on any machine; from
// float input it matches cv::pyrDown to rounding. Allocates nothing. False
// (dst untouched) if the sizes, types or scratch do not fit.
bool pyrDownToFloat(const cv::Mat& src, cv::Mat& dst, std::span<float> rows);

// dst(y, x) = sum_j ky[j] * sum_i kx[i] * src(origin.y + y + j - anchor.y,
//                                             origin.x + x + i - anchor.x)
// for the dst.cols x dst.rows output whose top-left sits on `origin` of src,
// src's edge pixels repeated beyond it (cv::sepFilter2D of the whole of src,
// CV_32F, BORDER_REPLICATE, cropped at origin). src, dst: CV_32FC1. rows:
// scratch of at least (dst.rows + ky.size() - 1) * dst.cols floats.
// Allocates nothing. False (dst untouched) if types or scratch do not fit.
bool separableFilter(const cv::Mat& src, std::span<const float> kx, std::span<const float> ky,
                     cv::Point anchor, cv::Point origin, cv::Mat& dst, std::span<float> rows);

}  // namespace alignd
