#pragma once

#include <array>
#include <cstdint>
#include <vector>

#include <opencv2/core.hpp>

#include "daemon/core/status.h"

namespace alignd {

// Options of the per-frame quality score (config section `quality:`).
struct QualityOptions {
  bool enabled = true;
  int downscale = 2;        // 1, 2 or 4: SSIM on a copy shrunk by this factor (INTER_AREA)
  double dataRange = 0.0;   // L of SSIM's constants; 0: by type (255 or 65535)
  int summaryWindow = 100;  // frame sets in the rolling summary
  double flagBelow = 0.80;  // frame sets scoring below this are flagged in the index
};

// Checks ranges; the error names the field (config key) and the reason.
Status validateQualityOptions(const QualityOptions& options);

// SSIM as Wang et al. (2004) define it: 11x11 Gaussian window, sigma 1.5,
// K1 = 0.01, K2 = 0.03, averaged over the map without the 5 px border the
// window cannot fill (as scikit-image's structural_similarity with
// gaussian_weights=True, use_sample_covariance=False). Allocating form for
// tools and tests; a and b of one size and type (8/16-bit or float, one
// channel). NaN if the images are smaller than the window.
double ssim(const cv::Mat& a, const cv::Mat& b, double dataRange = 0.0);
// The same SSIM map averaged over the pixels where `mask` (CV_8UC1, a's
// size) is non-zero instead of over all of them (still without the border;
// each window reads the whole image, masked or not). NaN as ssim(), for a
// mask of another size or type, or when no pixel counts.
double ssimMasked(const cv::Mat& a, const cv::Mat& b, const cv::Mat& mask, double dataRange = 0.0);

// SSIM over the valid overlap of two aligned images, optionally on a shrunk
// copy (the scale is recorded with each score). Buffers are sized at
// create() for the whole image; measuring writes only into them and
// allocates nothing. The same definition as ssim() (11x11 Gaussian window,
// sigma 1.5, windows wholly inside the overlap), computed by a separable
// window on the fly instead of five cv::GaussianBlur calls; the shrunk copy is
// the exact mean of each k x k block in float (INTER_AREA without rounding).
//
// Thread safety: none; one thread owns it.
class SsimMeter {
 public:
  // imageSize/imageType: of the aligned images (CV_8UC1 or CV_16UC1).
  static Result<SsimMeter> create(const QualityOptions& options, cv::Size imageSize, int imageType);

  // SSIM of a and b over `overlap` (clipped to the image). NaN if the images
  // do not match create()'s size and type or the overlap is smaller than the
  // window at the measuring scale.
  double measure(const cv::Mat& a, const cv::Mat& b, cv::Rect overlap);
  int scale() const { return options_.downscale; }  // 1/scale of full resolution
  bool flagged(double score) const { return !(score >= options_.flagBelow); }

 private:
  SsimMeter(const QualityOptions& options, cv::Size imageSize, int imageType);

  QualityOptions options_;
  cv::Size imageSize_;
  int imageType_;
  double c1_ = 0.0;
  double c2_ = 0.0;
  cv::Mat a_, b_;              // CV_32F, shrunk, minus the offset (see measure())
  std::vector<float> rows_;    // the separable window's vertical sums: 5 rows of width
  std::vector<float> sums_;    // and its horizontal sums: 5 rows
  std::array<float, 11> g_{};  // the Gaussian window, 11 taps, sigma 1.5
};

// The rolling summary of the last `window` scores, for health.
struct QualityStats {
  std::uint64_t count = 0;    // scores ever pushed
  std::uint64_t flagged = 0;  // of which below the threshold
  int windowCount = 0;        // scores in the window
  double last = 0.0;
  double mean = 0.0;  // over the window
  double min = 0.0;   // over the window
};

// Thread safety: none; the owner copies stats() out for health.
class QualitySummary {
 public:
  QualitySummary(int window, double flagBelow);
  void push(double score);  // NaN scores are not counted
  QualityStats stats() const;

 private:
  std::vector<double> ring_;
  int next_ = 0;
  int size_ = 0;
  std::uint64_t count_ = 0;
  std::uint64_t flagged_ = 0;
  double last_ = 0.0;
  double flagBelow_;
};

}  // namespace alignd
