#include "daemon/pipeline/set_quality.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "daemon/core/clock.h"

namespace alignd {

SetQuality::SetQuality(const QualityOptions& options) : options_(options) {}

Result<std::unique_ptr<SetQuality>> SetQuality::create(const QualityOptions& options, int cameras,
                                                       cv::Size alignedSize, int type) {
  std::unique_ptr<SetQuality> q(new SetQuality(options));
  if (!options.enabled) return q;
  for (int c = 1; c < cameras; ++c) {
    auto meter = SsimMeter::create(options, alignedSize, type);
    if (!meter) return Status::error("quality: " + meter.message());
    q->meters_.push_back(std::move(meter).value());
  }
  q->summary_ = std::make_unique<QualitySummary>(options.summaryWindow, options.flagBelow);
  return q;
}

void SetQuality::score(const FrameSet& aligned, const cv::Rect& overlap, SetRecord& record) {
  if (meters_.empty()) return;
  const std::int64_t t0 = monotonicNs();
  // The set scores what its worst camera scores.
  double worst = std::numeric_limits<double>::infinity();
  for (int c = 1; c < aligned.cameras; ++c) {
    const double s = meters_[static_cast<std::size_t>(c - 1)].measure(
        aligned.frames[0]->image, aligned.frames[c]->image, overlap);
    if (std::isnan(s)) {
      worst = s;
      break;
    }
    worst = std::min(worst, s);
  }
  time_.add(monotonicNs() - t0);
  if (std::isnan(worst)) return;
  record.ssim = worst;
  record.lowQuality = meters_[0].flagged(worst);
  summary_->push(worst);
  const QualityStats q = summary_->stats();
  last_.store(q.last, std::memory_order_relaxed);
  mean_.store(q.mean, std::memory_order_relaxed);
  min_.store(q.min, std::memory_order_relaxed);
  windowCount_.store(q.windowCount, std::memory_order_relaxed);
  flagged_.store(q.flagged, std::memory_order_relaxed);
  count_.store(q.count, std::memory_order_relaxed);
}

QualityStageStats SetQuality::stats() const {
  QualityStageStats s;
  s.enabled = options_.enabled;
  s.scale = options_.downscale;
  s.window = options_.summaryWindow;
  s.flagBelow = options_.flagBelow;
  s.stats.last = last_.load(std::memory_order_relaxed);
  s.stats.mean = mean_.load(std::memory_order_relaxed);
  s.stats.min = min_.load(std::memory_order_relaxed);
  s.stats.windowCount = windowCount_.load(std::memory_order_relaxed);
  s.stats.count = count_.load(std::memory_order_relaxed);
  s.stats.flagged = flagged_.load(std::memory_order_relaxed);
  s.cost = time_.summary();
  return s;
}

}  // namespace alignd
