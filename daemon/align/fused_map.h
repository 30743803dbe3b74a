#pragma once

#include <opencv2/core.hpp>

#include "daemon/align/calibration.h"

namespace alignd {

// One camera's fused fixed-point map: undistortion + rectification + (for a
// non-reference camera) the disparity shift, all in one cv::remap.
//
// The shift is applied by moving the principal point of the camera's new
// projection before the map is built, so it costs nothing on the hot path.
//
// Thread safety: immutable after build(); apply() may be called from any
// thread (it only reads the map). The map owns its matrices.
class FusedRectifyMap {
 public:
  FusedRectifyMap() = default;

  // rectRotation: rotation from the camera's frame into the common rectified
  // frame. newCamera: the projection of the rectified (and shifted) view.
  static FusedRectifyMap build(const CameraIntrinsics& intrinsics, const cv::Matx33d& rectRotation,
                               const cv::Matx33d& newCamera, cv::Size outputSize);

  // dst must be pre-sized (outputSize(), same type as src): the hot path does
  // one cv::remap (INTER_LINEAR, BORDER_CONSTANT 0) and never allocates dst.
  void apply(const cv::Mat& src, cv::Mat& dst) const;

  const cv::Mat& xy() const { return xy_; }          // CV_16SC2 integer source coordinates
  const cv::Mat& fraction() const { return fraction_; }  // CV_16UC1 interpolation table index
  cv::Size outputSize() const { return xy_.size(); }
  // Where every output pixel samples inside the source image (no border).
  cv::Rect validRect() const { return valid_; }
  bool empty() const { return xy_.empty(); }

 private:
  cv::Mat xy_;
  cv::Mat fraction_;
  cv::Rect valid_;
};

}  // namespace alignd
