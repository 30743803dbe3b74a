#include "tools/eval/ssim.h"

#include <limits>

#include <opencv2/imgproc.hpp>

namespace alignd::eval {

double ssim(const cv::Mat& a, const cv::Mat& b, cv::Rect roi) {
  constexpr int kWindow = 11;
  constexpr int kHalf = kWindow / 2;
  constexpr double kSigma = 1.5;
  const double nan = std::numeric_limits<double>::quiet_NaN();
  if (a.empty() || a.size() != b.size() || a.type() != b.type() || a.channels() != 1 ||
      (a.depth() != CV_8U && a.depth() != CV_16U)) {
    return nan;
  }
  roi &= cv::Rect(cv::Point(0, 0), a.size());
  if (roi.width < kWindow || roi.height < kWindow) return nan;
  const double range = a.depth() == CV_8U ? 255.0 : 65535.0;
  const double c1 = (0.01 * range) * (0.01 * range);
  const double c2 = (0.03 * range) * (0.03 * range);

  cv::Mat x, y;
  a(roi).convertTo(x, CV_64F);
  b(roi).convertTo(y, CV_64F);
  auto blur = [&](const cv::Mat& m) {
    cv::Mat out;
    cv::GaussianBlur(m, out, cv::Size(kWindow, kWindow), kSigma, kSigma, cv::BORDER_REFLECT);
    return out;
  };
  const cv::Mat mx = blur(x), my = blur(y);
  const cv::Mat mxx = mx.mul(mx), myy = my.mul(my), mxy = mx.mul(my);
  const cv::Mat sxx = blur(x.mul(x)) - mxx;
  const cv::Mat syy = blur(y.mul(y)) - myy;
  const cv::Mat sxy = blur(x.mul(y)) - mxy;
  cv::Mat num = (2.0 * mxy + c1).mul(2.0 * sxy + c2);
  cv::Mat den = (mxx + myy + c1).mul(sxx + syy + c2);
  cv::Mat map;
  cv::divide(num, den, map);
  // Windows centred kHalf or more from the roi's edge lie wholly inside it.
  const cv::Rect inner(kHalf, kHalf, roi.width - 2 * kHalf, roi.height - 2 * kHalf);
  return cv::mean(map(inner))[0];
}

}  // namespace alignd::eval
