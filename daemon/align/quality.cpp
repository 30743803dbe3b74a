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
// With `mask` (CV_8UC1, a's size), the map is averaged over the pixels
// where it is non-zero only (NaN if none).
double ssimCore(const cv::Mat& a, const cv::Mat& b, double offset, double c1, double c2,
                cv::Mat& aa, cv::Mat& bb, cv::Mat& ab, cv::Mat& muA, cv::Mat& muB, cv::Mat& sAA,
                cv::Mat& sBB, cv::Mat& sAB, const cv::Mat* mask = nullptr) {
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
  double counted = 0.0;
  for (int y = kBorder; y < a.rows - kBorder; ++y) {
    const std::uint8_t* m = mask != nullptr ? mask->ptr<std::uint8_t>(y) : nullptr;
    const float* ma = muA.ptr<float>(y);
    const float* mb = muB.ptr<float>(y);
    const float* saa = sAA.ptr<float>(y);
    const float* sbb = sBB.ptr<float>(y);
    const float* sab = sAB.ptr<float>(y);
    double rowSum = 0.0;
    for (int x = kBorder; x < a.cols - kBorder; ++x) {
      if (m != nullptr && m[x] == 0) continue;
      counted += 1.0;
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
  if (mask != nullptr) return counted > 0.0 ? sum / counted : kNaN;
  return sum / (static_cast<double>(rows) * cols);
}

// The SIMD width comes from the compiler's vectoriser; on x86-64 the row
// loops are also built for x86-64-v3 (AVX2 with FMA) and x86-64-v4 (AVX-512)
// and picked at run time (ifunc); aarch64 vectorises with NEON as it is.
// ("avx2,fma" would have made two clones, AVX2 without FMA and FMA alone:
// 2.46 ms per 1/2-scale SSIM against 1.61 ms with these, BM_QualitySsim, one
// run on an AVX-512 machine.)
#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__) && \
    !defined(__SANITIZE_ADDRESS__) && !defined(__SANITIZE_THREAD__)
#define ALIGND_SSIM_CLONES \
  __attribute__((target_clones("arch=x86-64-v4", "arch=x86-64-v3", "default")))
#else
#define ALIGND_SSIM_CLONES
#endif

// Vertical pass of the window for one output row: the weighted sums over 11
// rows of a, b, a², b² and ab, kept in registers per column (the loop over
// the taps is unrolled, the one over the columns vectorised) and written once.
ALIGND_SSIM_CLONES
void windowRows(const float* const* ra, const float* const* rb, const float* g, int w,
                float* __restrict ma, float* __restrict mb, float* __restrict saa,
                float* __restrict sbb, float* __restrict sab) {
  const float* a[kWindow];
  const float* b[kWindow];
  float wt[kWindow];
  for (int t = 0; t < kWindow; ++t) {
    a[t] = ra[t];
    b[t] = rb[t];
    wt[t] = g[t];
  }
  for (int x = 0; x < w; ++x) {
    float s0 = 0.0f, s1 = 0.0f, s2 = 0.0f, s3 = 0.0f, s4 = 0.0f;
#pragma GCC unroll 11
    for (int t = 0; t < kWindow; ++t) {
      const float va = a[t][x];
      const float vb = b[t][x];
      const float wa = wt[t] * va;
      const float wb = wt[t] * vb;
      s0 += wa;
      s1 += wb;
      s2 += wa * va;
      s3 += wb * vb;
      s4 += wa * vb;
    }
    ma[x] = s0;
    mb[x] = s1;
    saa[x] = s2;
    sbb[x] = s3;
    sab[x] = s4;
  }
}

// Horizontal pass and the SSIM formula for the n = w - 10 windows of one row;
// returns their sum. in: the 5 vertical sums; out: n floats of scratch.
ALIGND_SSIM_CLONES
double windowColumnsSsim(const float* const* in, const float* g, int n, float* __restrict out,
                         float off, float c1, float c2) {
  const float* __restrict pa = in[0];
  const float* __restrict pb = in[1];
  const float* __restrict paa = in[2];
  const float* __restrict pbb = in[3];
  const float* __restrict pab = in[4];
  float wt[kWindow];
  for (int t = 0; t < kWindow; ++t) wt[t] = g[t];
  for (int x = 0; x < n; ++x) {
    float ma = 0.0f, mb = 0.0f, saa = 0.0f, sbb = 0.0f, sab = 0.0f;
#pragma GCC unroll 11
    for (int t = 0; t < kWindow; ++t) {
      ma += wt[t] * pa[x + t];
      mb += wt[t] * pb[x + t];
      saa += wt[t] * paa[x + t];
      sbb += wt[t] * pbb[x + t];
      sab += wt[t] * pab[x + t];
    }
    const float va = saa - ma * ma;
    const float vb = sbb - mb * mb;
    const float cov = sab - ma * mb;
    const float la = ma + off;
    const float lb = mb + off;
    out[x] =
        ((2.0f * la * lb + c1) * (2.0f * cov + c2)) / ((la * la + lb * lb + c1) * (va + vb + c2));
  }
  // Eight partial sums (a float reduction is not reordered by the compiler
  // on its own), added in double.
  float part[8] = {};
  int x = 0;
  for (; x + 8 <= n; x += 8) {
    for (int l = 0; l < 8; ++l) part[l] += out[x + l];
  }
  double sum = 0.0;
  for (int l = 0; l < 8; ++l) sum += static_cast<double>(part[l]);
  for (; x < n; ++x) sum += static_cast<double>(out[x]);
  return sum;
}

// dst (CV_32F, src.size()/k) = mean of each k x k block of src (8 or 16 bit)
// minus `offset`; k is 2 or 4 (validateQualityOptions).
template <typename T>
ALIGND_SSIM_CLONES void shrink(const cv::Mat& src, int k, float offset, cv::Mat& dst) {
  const float scale = 1.0f / static_cast<float>(k * k);
  for (int y = 0; y < dst.rows; ++y) {
    float* d = dst.ptr<float>(y);
    for (int x = 0; x < dst.cols; ++x) d[x] = 0.0f;
    for (int dy = 0; dy < k; ++dy) {
      const T* s = src.ptr<T>(y * k + dy);
      if (k == 2) {
        for (int x = 0; x < dst.cols; ++x) {
          d[x] += static_cast<float>(s[2 * x]) + static_cast<float>(s[2 * x + 1]);
        }
      } else {  // k == 4
        for (int x = 0; x < dst.cols; ++x) {
          const T* q = s + 4 * x;
          d[x] += (static_cast<float>(q[0]) + static_cast<float>(q[1])) +
                  (static_cast<float>(q[2]) + static_cast<float>(q[3]));
        }
      }
    }
    for (int x = 0; x < dst.cols; ++x) d[x] = d[x] * scale - offset;
  }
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

namespace {

// ssim() and ssimMasked(): mask null or CV_8UC1 of a's size.
double ssimAllocating(const cv::Mat& a, const cv::Mat& b, const cv::Mat* mask, double dataRange) {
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
                  muB, sAA, sBB, sAB, mask);
}

}  // namespace

double ssim(const cv::Mat& a, const cv::Mat& b, double dataRange) {
  return ssimAllocating(a, b, nullptr, dataRange);
}

double ssimMasked(const cv::Mat& a, const cv::Mat& b, const cv::Mat& mask, double dataRange) {
  if (mask.size() != a.size() || mask.type() != CV_8UC1) return kNaN;
  return ssimAllocating(a, b, &mask, dataRange);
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
  a_.create(small, CV_32F);
  b_.create(small, CV_32F);
  rows_.assign(5 * static_cast<std::size_t>(small.width), 0.0f);
  sums_.assign(5 * static_cast<std::size_t>(small.width), 0.0f);
  const cv::Mat g = cv::getGaussianKernel(kWindow, kSigma, CV_32F);
  for (int t = 0; t < kWindow; ++t) g_[static_cast<std::size_t>(t)] = g.at<float>(t);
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
  // The offset (about the images' mean; the shrunk copy has the same mean)
  // keeps E[x²] - E[x]² from cancelling in float; the luminance term adds it
  // back.
  const double offset = 0.5 * (cv::mean(a(overlap))[0] + cv::mean(b(overlap))[0]);
  const auto off = static_cast<float>(offset);
  const cv::Rect r(cv::Point(0, 0), small);
  cv::Mat fa = a_(r);
  cv::Mat fb = b_(r);
  if (k == 1) {
    a(overlap).convertTo(fa, CV_32F, 1.0, -offset);
    b(overlap).convertTo(fb, CV_32F, 1.0, -offset);
  } else if (imageType_ == CV_8UC1) {
    shrink<std::uint8_t>(a(overlap), k, off, fa);
    shrink<std::uint8_t>(b(overlap), k, off, fb);
  } else {
    shrink<std::uint16_t>(a(overlap), k, off, fa);
    shrink<std::uint16_t>(b(overlap), k, off, fb);
  }
  const int w = small.width;
  const int n = w - 2 * kBorder;
  const auto stride = static_cast<std::size_t>(imageSize_.width / k);
  float* v[5];
  float* h[5];
  for (std::size_t q = 0; q < 5; ++q) {
    v[q] = rows_.data() + q * stride;
    h[q] = sums_.data() + q * stride;
  }
  const float* ra[kWindow];
  const float* rb[kWindow];
  double sum = 0.0;
  for (int y = kBorder; y < small.height - kBorder; ++y) {
    for (int t = 0; t < kWindow; ++t) {
      ra[t] = fa.ptr<float>(y - kBorder + t);
      rb[t] = fb.ptr<float>(y - kBorder + t);
    }
    windowRows(ra, rb, g_.data(), w, v[0], v[1], v[2], v[3], v[4]);
    const float* vin[5] = {v[0], v[1], v[2], v[3], v[4]};
    sum += windowColumnsSsim(vin, g_.data(), n, h[0], off, static_cast<float>(c1_),
                             static_cast<float>(c2_));
  }
  return sum / (static_cast<double>(small.height - 2 * kBorder) * n);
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
