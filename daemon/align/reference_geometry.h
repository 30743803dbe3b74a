#pragma once

#include <memory>
#include <vector>

#include <opencv2/core.hpp>

#include "daemon/align/calibration.h"
#include "daemon/align/disparity_derivative.h"
#include "daemon/align/rig_aligner.h"
#include "daemon/core/status.h"

namespace alignd {

// The reference camera's output is its raw image, untouched, when undistorting
// it would move no pixel by more than this (pixels). 0.1 px is a tenth of the
// error budget of the alignment (0.1 px mean end-point error on flat ground)
// and well below what bilinear resampling itself blurs.
inline constexpr double kReferencePassthroughMaxPx = 0.1;

// The largest displacement, over every pixel u of an image of `size`, of the
// undistort-only map of `camera` (same camera matrix, no distortion):
// |K·distort(K⁻¹·u) - u|, in pixels. 0 for a lens without distortion.
// Negative if OpenCV rejects the intrinsics.
double undistortionDisplacementPx(const CameraIntrinsics& camera, cv::Size size);

// Reference-geometry alignment: the output keeps camera 0's own geometry and
// every other camera is mapped straight into it with one fused fixed-point
// map, instead of rectifying every camera.
//
// For an output pixel u of the reference, the ray r(u) in camera 0's frame
// meets the ground plane n·X = Z; camera i sees that point at
//   x_i ~ M_i(d)·r(u),   M_i(d) = R_i + T_i·nᵀ/Z = R_i + T_i·nᵀ·d/(f·B)
// (the plane-induced homography in normalised coordinates, x_i = R_i·X + T_i
// as the calibration has it), which is then distorted with camera i's lens and
// projected with its K_i. The plane and the disparity are those of the
// rectified mode (RigAligner): n is the rectified optical axis (the third row
// of camera 0's rectifying rotation), Z the distance along it and d = f·B/Z
// with f the rectified focal length (RigAligner::rectifiedFocalPx) and B the
// baseline |T_1|. So a disparity (config, altitude, control socket) stands for
// the same ground in both modes, and at the same d both modes make the same
// ground points coincide; only the output frame differs.
//
// The reference camera's own map:
//  - passthrough (no resampling, one copy) when undistortionDisplacementPx()
//    is at most options.passthroughMaxPx: r(u) is then the exact ray of raw
//    pixel u (its lens undistorted numerically), so the other cameras land on
//    the raw reference image exactly and the output keeps the reference lens's
//    (negligible) distortion;
//  - otherwise an undistort-only map to the pinhole camera K_0: r(u) = K_0⁻¹·u.
// A pair then costs one remap (plus a copy of the reference), or two when the
// reference lens must be undistorted. The output has camera 0's size and
// field of view; validOverlap comes from the maps.
//
// Thread safety: immutable after create(); buildMaps() may run on any thread.
class ReferenceGeometry {
 public:
  struct Options {
    // Passthrough when the reference undistortion moves no pixel further than
    // this; >= 0, finite. A large value keeps the reference lens's distortion
    // in the output whatever it is (every camera still maps into it exactly).
    double passthroughMaxPx = kReferencePassthroughMaxPx;
  };

  // rectRotation0: camera 0's rectifying rotation (RigAligner::rectRotation(0)),
  // whose third row is the plane normal; focalPx, baseline: f and B of d = f·B/Z.
  static Result<ReferenceGeometry> create(const RigCalibration& calibration,
                                          const cv::Matx33d& rectRotation0, double focalPx,
                                          double baseline, const Options& options);

  // Every camera's map at disparity d (a MapSet as RigAligner::buildMaps
  // gives: maps[0] the reference's, validOverlap their common valid pixels).
  // nullptr if d is not finite.
  std::unique_ptr<MapSet> buildMaps(double disparityPx) const;

  // M_i(d) above (camera 0: the identity).
  cv::Matx33d planeHomography(int camera, double disparityPx) const;
  // Where camera `camera`'s raw image shows the ground point seen at output
  // pixel `output`, at disparity d (double precision; the maps hold the same
  // to 1/32 px). False if the ground lies behind either camera.
  bool sourcePosition(int camera, cv::Point2d output, double disparityPx, cv::Point2d* out) const;
  // The same for a list of output points at any disparity (the rays found
  // once): RigAligner::sourceProbe in this mode.
  SourceProbe sourceProbe(int camera) const;
  // Output pixels of points given in camera 0's frame (through the reference
  // lens when passthrough, else through K_0).
  std::vector<cv::Point2d> projectToOutput(const std::vector<cv::Point3d>& points) const;

  // How an aligned image of camera i moves against the reference per pixel of
  // disparity error (the map's source step -J⁻¹·∂map/∂d at the image centre).
  // The rectified mode's counterpart is RigAligner::shiftPerPixel(i): the
  // disparity tracker measures the residual along it.
  cv::Vec2d shiftPerPixel(int camera) const { return shiftPerPixel_[camera]; }

  bool referencePassthrough() const { return passthrough_; }
  double referenceDistortionPx() const { return referenceDistortionPx_; }
  const cv::Vec3d& planeNormal() const { return normal_; }  // unit, camera 0's frame
  cv::Size outputSize() const { return calibration_.imageSize; }
  int cameraCount() const { return calibration_.cameraCount(); }

 private:
  // The reference ray (z = 1) of output pixel (x, y).
  cv::Point2d rayAt(cv::Point2d output) const;
  cv::Mat buildOtherMap(int camera, double disparityPx) const;  // CV_32FC2 source positions

  RigCalibration calibration_;
  cv::Vec3d normal_;
  double dPerInverseZ_ = 0.0;  // f·B: d = f·B/Z
  bool passthrough_ = false;
  double referenceDistortionPx_ = 0.0;
  // Passthrough only: the exact ray (x, y, 1) of every raw reference pixel,
  // CV_32FC2 (the reference lens undistorted once, at create()).
  std::shared_ptr<const cv::Mat> rays_;
  std::vector<cv::Vec2d> shiftPerPixel_;
};

}  // namespace alignd
