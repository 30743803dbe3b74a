#pragma once

#include <atomic>
#include <memory>
#include <vector>

#include <opencv2/core.hpp>

#include "daemon/align/quality.h"
#include "daemon/core/frame_set.h"
#include "daemon/core/set_item.h"
#include "daemon/core/status.h"
#include "daemon/pipeline/latency_window.h"

namespace alignd {

// The quality stage's statistics, as health and the run summary show them.
struct QualityStageStats {
  bool enabled = false;
  int scale = 1;   // SSIM measured at 1/scale of full resolution
  int window = 0;  // sets in the rolling summary
  double flagBelow = 0.0;
  QualityStats stats;           // last/mean/min over the window; count/flagged ever
  LatencyWindow::Summary cost;  // quality-thread time per set spent on SSIM
};

// Scores each aligned set: SSIM of the reference against every other camera
// over the valid overlap, the set scoring what its worst camera scores, into
// the set's record; summarised over a rolling window.
//
// Thread safety: score() on the quality thread only; stats() from any thread.
// Allocates at create() only (one SsimMeter per other camera).
class SetQuality {
 public:
  // options.enabled false: score() leaves every record unscored.
  static Result<std::unique_ptr<SetQuality>> create(const QualityOptions& options, int cameras,
                                                    cv::Size alignedSize, int type);
  void score(const FrameSet& aligned, const cv::Rect& overlap, SetRecord& record);
  QualityStageStats stats() const;

 private:
  explicit SetQuality(const QualityOptions& options);

  QualityOptions options_;
  std::vector<SsimMeter> meters_;  // one per other camera
  std::unique_ptr<QualitySummary> summary_;
  LatencyWindow time_;
  std::atomic<double> last_{0.0}, mean_{0.0}, min_{0.0};
  std::atomic<std::uint64_t> count_{0}, flagged_{0};
  std::atomic<int> windowCount_{0};
};

}  // namespace alignd
