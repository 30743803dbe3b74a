#pragma once

#include <opencv2/core.hpp>

#include <memory>
#include <string_view>

#include "daemon/align/calibration.h"
#include "daemon/core/status.h"
#include "daemon/remap/remap_offset.h"
#include "daemon/remap/remapper.h"

namespace alignd {

// One camera's fused fixed-point map: undistortion + rectification + (for a
// non-reference camera) the disparity shift, all in one cv::remap.
//
// The shift is applied by moving the principal point of the camera's new
// projection before the map is built, so it costs nothing on the hot path.
// The map is OpenCV's fixed-point form (CV_16SC2 integer source position +
// CV_16UC1 index into the 32x32 bilinear weight table), which remaps about
// twice as fast as float maps and is half their size.
//
// Thread safety: immutable after build(); apply() may be called from any
// thread at the same time (it only reads the map). The map owns its matrices;
// moving it is cheap (cv::Mat headers), copying shares the data.
class FusedRectifyMap {
 public:
  FusedRectifyMap() = default;

  // rectRotation: rotation from the camera's frame into the common rectified
  // frame. newCamera: the projection of the rectified (and shifted) view.
  // sourceSize: the camera's image size (empty: the same as outputSize).
  // Returns an empty map if OpenCV rejects the input (validated calibrations
  // do not fail).
  static FusedRectifyMap build(const CameraIntrinsics& intrinsics, const cv::Matx33d& rectRotation,
                               const cv::Matx33d& newCamera, cv::Size outputSize,
                               cv::Size sourceSize = {});
  // A map built elsewhere in OpenCV's fixed-point form (xy CV_16SC2, fraction
  // CV_16UC1, both of the output size; cv::convertMaps gives them). Empty if
  // the types or sizes do not match.
  static FusedRectifyMap fromFixedPoint(cv::Mat xy, cv::Mat fraction, cv::Size sourceSize);
  // The map that leaves an image as it is (output = source, same size):
  // apply() is one copy, no resampling; xy() and fraction() are empty and
  // validRect() is the whole image. For a reference camera whose own geometry
  // is the output geometry (see reference_geometry.h).
  static FusedRectifyMap passthrough(cv::Size size);

  // The hot path: exactly one cv::remap (INTER_LINEAR, BORDER_CONSTANT 0).
  // src must be sourceSize(); dst must be pre-sized to outputSize() with src's
  // type and must not be src. dst is never (re)allocated: a mismatch is a
  // programming error, asserted in debug builds; release builds leave dst
  // untouched and return false. No exceptions, no allocation.
  bool apply(const cv::Mat& src, cv::Mat& dst) const { return apply(src, dst, {}); }
  // The same with the map shifted by a disparity offset Δ (remap_offset.h):
  // as if the map had been built for its disparity + Δ, to the accuracy of
  // the derivative (RigAligner::buildMaps measures how far that holds). A
  // zero offset, or a map without a derivative (one that does not move with
  // the disparity, e.g. the reference camera's), is apply() above, bit for
  // bit. No allocation; the fast and the cv::remap paths give the same result.
  bool apply(const cv::Mat& src, cv::Mat& dst, const DisparityOffset& offset) const;

  // ∂src/∂d per offset block (CV_32FC2, remap_offset.h), kept for apply()
  // with an offset. Set by the map's builder, before useRemapper(). Fails if
  // the size does not fit the map.
  Status setDisparityDerivative(cv::Mat dSrcDd);
  const cv::Mat& disparityDerivative() const { return dSrcDd_; }

  const cv::Mat& xy() const { return xy_; }              // CV_16SC2 integer source coordinates
  const cv::Mat& fraction() const { return fraction_; }  // CV_16UC1 interpolation table index
  cv::Size outputSize() const { return passthrough_ ? sourceSize_ : xy_.size(); }
  cv::Size sourceSize() const { return sourceSize_; }
  // The largest axis-aligned rectangle of output pixels whose source position
  // (at the map's 1/32 pixel resolution) lies inside [0, w-1] x [0, h-1] of
  // the source, so that nothing in it is border fill.
  cv::Rect validRect() const { return valid_; }
  bool empty() const { return xy_.empty() && !passthrough_; }
  bool isPassthrough() const { return passthrough_; }

  // Makes apply() run the remapper called `name` ("opencv" or "fast", see
  // daemon/remap/remapper.h; the same result either way) for images of
  // `pixelType` (CV_8UC1 or CV_16UC1) instead of calling cv::remap itself.
  // Off the frame path ("fast" derives its compact map here, tens of ms per
  // megapixel); call it before the map is handed to the align thread.
  Status useRemapper(std::string_view name, int pixelType);
  const Remapper* remapper() const { return remapper_.get(); }  // nullptr: cv::remap

 private:
  cv::Mat xy_;
  cv::Mat fraction_;
  cv::Mat dSrcDd_;  // empty: the map does not move with the disparity
  cv::Size sourceSize_;
  cv::Rect valid_;
  bool passthrough_ = false;
  std::shared_ptr<const Remapper> remapper_;  // immutable; copies of the map share it
};

}  // namespace alignd
