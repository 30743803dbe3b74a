#include "daemon/align/quality.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>

#include <opencv2/imgproc.hpp>

namespace alignd {

namespace {

constexpr int kWindow = 11;
constexpr double kSigma = 1.5;
constexpr int kBorder = kWindow / 2;
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

double rangeFor(int depth, double dataRange) {
  if (dataRange > 0.0) return dataRange;
  switch (depth) {
    case CV_8U:
      return 255.0;
    case CV_16U:
      return 65535.0;
    default:
      return 1.0;
  }
}

// The SSIM map of a and b (CV_32F, same size, both minus `offset`) averaged
// without the border. The offset (about the images' mean) keeps E[x²] - E[x]²
// from cancelling in float; the luminance term adds it back.
// Every other Mat must be of a's size and type (or empty in the allocating
// form); blurs are isolated so that pixels outside a ROI are never read.
double ssimCore(const cv::Mat& a, const cv::Mat& b, double offset, double c1, double c2,
                cv::Mat& aa, cv::Mat& bb, cv::Mat& ab, cv::Mat& muA, cv::Mat& muB, cv::Mat& sAA,
                cv::Mat& sBB, cv::Mat& sAB) {
  const int border = cv::BORDER_REFLECT | cv::BORDER_ISOLATED;
  const cv::Size win(kWindow, kWindow);
  cv::multiply(a, a, aa);
  cv::multiply(b, b, bb);
  cv::multiply(a, b, ab);
  cv::GaussianBlur(a, muA, win, kSigma, kSigma, border);
  cv::GaussianBlur(b, muB, win, kSigma, kSigma, border);
  cv::GaussianBlur(aa, sAA, win, kSigma, kSigma, border);
  cv::GaussianBlur(bb, sBB, win, kSigma, kSigma, border);
  cv::GaussianBlur(ab, sAB, win, kSigma, kSigma, border);
  const auto fc1 = static_cast<float>(c1);
  const auto fc2 = static_cast<float>(c2);
  const auto off = static_cast<float>(offset);
  double sum = 0.0;
  const int rows = a.rows - 2 * kBorder;
  const int cols = a.cols - 2 * kBorder;
  for (int y = kBorder; y < a.rows - kBorder; ++y) {
    const float* ma = muA.ptr<float>(y);
    const float* mb = muB.ptr<float>(y);
    const float* saa = sAA.ptr<float>(y);
    const float* sbb = sBB.ptr<float>(y);
    const float* sab = sAB.ptr<float>(y);
    double rowSum = 0.0;
    for (int x = kBorder; x < a.cols - kBorder; ++x) {
      const float va = saa[x] - ma[x] * ma[x];
      const float vb = sbb[x] - mb[x] * mb[x];
      const float cov = sab[x] - ma[x] * mb[x];
      const float la = ma[x] + off;
      const float lb = mb[x] + off;
      rowSum += static_cast<double>(((2.0f * la * lb + fc1) * (2.0f * cov + fc2)) /
                                    ((la * la + lb * lb + fc1) * (va + vb + fc2)));
    }
    sum += rowSum;
  }
  return sum / (static_cast<double>(rows) * cols);
}

}  // namespace

Status validateQualityOptions(const QualityOptions& o) {
  auto bad = [](const char* key, const std::string& why) {
    return Status::error(std::string("quality: field '") + key + "': " + why);
  };
  if (o.downscale != 1 && o.downscale != 2 && o.downscale != 4) {
    return bad("downscale", "must be 1, 2 or 4, got " + std::to_string(o.downscale));
  }
  if (!(o.dataRange >= 0.0) || !std::isfinite(o.dataRange)) {
    return bad("data_range", "must be >= 0 (0: by image type), got " + std::to_string(o.dataRange));
  }
  if (o.summaryWindow < 1 || o.summaryWindow > 100000) {
    return bad("summary_window", "must be in [1, 100000], got " + std::to_string(o.summaryWindow));
  }
  if (!(o.flagBelow >= -1.0 && o.flagBelow <= 1.0)) {
    return bad("flag_below", "must be in [-1, 1], got " + std::to_string(o.flagBelow));
  }
  return Status::ok();
}

double ssim(const cv::Mat& a, const cv::Mat& b, double dataRange) {
  if (a.size() != b.size() || a.type() != b.type() || a.channels() != 1 || a.rows <= 2 * kBorder ||
      a.cols <= 2 * kBorder) {
    return kNaN;
  }
  const double l = rangeFor(a.depth(), dataRange);
  cv::Mat fa, fb, aa, bb, ab, muA, muB, sAA, sBB, sAB;
  const double offset = 0.5 * (cv::mean(a)[0] + cv::mean(b)[0]);
  a.convertTo(fa, CV_32F, 1.0, -offset);
  b.convertTo(fb, CV_32F, 1.0, -offset);
  return ssimCore(fa, fb, offset, (0.01 * l) * (0.01 * l), (0.03 * l) * (0.03 * l), aa, bb, ab, muA,
                  muB, sAA, sBB, sAB);
}

Result<SsimMeter> SsimMeter::create(const QualityOptions& options, cv::Size imageSize,
                                    int imageType) {
  if (Status s = validateQualityOptions(options); !s) return s;
  if (imageType != CV_8UC1 && imageType != CV_16UC1) {
    return Status::error("quality: images must be 8- or 16-bit single channel");
  }
  if (imageSize.width / options.downscale <= 2 * kBorder ||
      imageSize.height / options.downscale <= 2 * kBorder) {
    return Status::error("quality: image too small for SSIM at downscale " +
                         std::to_string(options.downscale));
  }
  return SsimMeter(options, imageSize, imageType);
}

SsimMeter::SsimMeter(const QualityOptions& options, cv::Size imageSize, int imageType)
    : options_(options), imageSize_(imageSize), imageType_(imageType) {
  const double l = rangeFor(CV_MAT_DEPTH(imageType), options.dataRange);
  c1_ = (0.01 * l) * (0.01 * l);
  c2_ = (0.03 * l) * (0.03 * l);
  const cv::Size small(imageSize.width / options.downscale, imageSize.height / options.downscale);
  smallA_.create(small, imageType);
  smallB_.create(small, imageType);
  for (cv::Mat* m : {&a_, &b_, &aa_, &bb_, &ab_, &muA_, &muB_, &sAA_, &sBB_, &sAB_}) {
    m->create(small, CV_32F);
  }
}

double SsimMeter::measure(const cv::Mat& a, const cv::Mat& b, cv::Rect overlap) {
  if (a.size() != imageSize_ || b.size() != imageSize_ || a.type() != imageType_ ||
      b.type() != imageType_) {
    return kNaN;
  }
  const int k = options_.downscale;
  overlap &= cv::Rect(cv::Point(0, 0), imageSize_);
  overlap.width -= overlap.width % k;
  overlap.height -= overlap.height % k;
  const cv::Size small(overlap.width / k, overlap.height / k);
  if (small.width <= 2 * kBorder || small.height <= 2 * kBorder) return kNaN;
  const cv::Rect r(cv::Point(0, 0), small);
  cv::Mat fa = a_(r);
  cv::Mat fb = b_(r);
  cv::Mat sa = k == 1 ? a(overlap) : smallA_(r);
  cv::Mat sb = k == 1 ? b(overlap) : smallB_(r);
  if (k != 1) {
    cv::resize(a(overlap), sa, small, 0, 0, cv::INTER_AREA);
    cv::resize(b(overlap), sb, small, 0, 0, cv::INTER_AREA);
  }
  const double offset = 0.5 * (cv::mean(sa)[0] + cv::mean(sb)[0]);
  sa.convertTo(fa, CV_32F, 1.0, -offset);
  sb.convertTo(fb, CV_32F, 1.0, -offset);
  cv::Mat aa = aa_(r), bb = bb_(r), ab = ab_(r), muA = muA_(r), muB = muB_(r), sAA = sAA_(r),
          sBB = sBB_(r), sAB = sAB_(r);
  return ssimCore(fa, fb, offset, c1_, c2_, aa, bb, ab, muA, muB, sAA, sBB, sAB);
}

QualitySummary::QualitySummary(int window, double flagBelow)
    : ring_(static_cast<std::size_t>(std::max(window, 1))), flagBelow_(flagBelow) {}

void QualitySummary::push(double score) {
  if (!std::isfinite(score)) return;
  ring_[static_cast<std::size_t>(next_)] = score;
  next_ = (next_ + 1) % static_cast<int>(ring_.size());
  size_ = std::min(size_ + 1, static_cast<int>(ring_.size()));
  ++count_;
  if (score < flagBelow_) ++flagged_;
  last_ = score;
}

QualityStats QualitySummary::stats() const {
  QualityStats s;
  s.count = count_;
  s.flagged = flagged_;
  s.windowCount = size_;
  s.last = last_;
  if (size_ == 0) return s;
  double sum = 0.0;
  double mn = ring_[0];
  for (int i = 0; i < size_; ++i) {
    const double v = ring_[static_cast<std::size_t>(i)];
    sum += v;
    mn = std::min(mn, v);
  }
  s.mean = sum / size_;
  s.min = mn;
  return s;
}

}  // namespace alignd
