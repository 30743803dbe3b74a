#pragma once

#include <memory>
#include <vector>

#include <opencv2/core.hpp>

#include "daemon/align/calibration.h"
#include "daemon/align/disparity_derivative.h"
#include "daemon/align/fused_map.h"
#include "daemon/core/shared_ref.h"
#include "daemon/core/status.h"

namespace alignd {

// The maps that align one frame set at one disparity: one FusedRectifyMap per
// camera (camera 0 the reference) and the rectangle where all cameras overlap
// with valid pixels. A Retired object: frame sets share it (SetPlan::maps).
//
// Every map that moves with the disparity carries its derivative, so a set
// can be aligned at disparityPx + Δ with the same maps (SetPlan::offsetPx,
// FusedRectifyMap::apply with an offset); offsetRangePx is how far that holds.
struct MapSet final : Retired {
  double disparityPx = 0.0;
  std::vector<FusedRectifyMap> maps;
  cv::Rect validOverlap;
  // The largest |Δ| for which every camera's map with offset Δ stays within
  // kOffsetTolerancePx (0.01 px) of its map built at disparityPx + Δ,
  // measured when the maps were built (DisparityDerivative::rangePx, the
  // least over the cameras). 0: no offset (maps built without derivatives).
  double offsetRangePx = 0.0;
};

class ReferenceGeometry;

// The output geometry (config `align.mode`). kRectified: every camera is
// rectified into the common frame of cv::stereoRectify (the published method).
// kReference: the output keeps the reference camera's own geometry and every
// other camera is mapped straight into it (reference_geometry.h).
enum class AlignMode { kRectified, kReference };

// Options of the rectification.
struct RectifyOptions {
  // cv::stereoRectify's alpha: 0 keeps only valid pixels, 1 keeps all source
  // pixels, -1 lets OpenCV choose. The rectified frame also defines the ground
  // plane and the disparity (d = f·B/Z) of kReference; its output is not cropped.
  double alpha = 0.0;
  AlignMode mode = AlignMode::kRectified;
  // kReference: the reference image is passed through without resampling when
  // its undistortion moves no pixel further than this (pixels, >= 0).
  double referencePassthroughMaxPx = 0.1;
};

// Turns a RigCalibration into maps. The common rectified frame is the one
// cv::stereoRectify (CALIB_ZERO_DISPARITY) gives for cameras 0 and 1; every
// further camera is rotated into the same frame. "Disparity" is the horizontal
// shift, in rectified pixels, between camera 0 and camera 1 for the ground;
// camera i is shifted by the matching vector f·b_i/Z (b_i its baseline in the
// rectified frame), so one scalar aligns the whole rig. A positive disparity
// is ground at a finite distance; 0 is ground at infinity. A camera whose
// centre lies off the rectified x-y plane (b_i.z != 0) also gets its focal
// length scaled by (Z - b_i.z)/Z, which is exact for flat ground at Z.
//
// At disparity 0 every camera's rectified view has the calibration's image
// size and one common new camera matrix (focal length and principal point of
// stereoRectify's P1); the maps read sources of that size too.
//
// Thread safety: immutable after create(); buildMaps() may run on any thread
// (the map builder runs off the frame path).
class RigAligner {
 public:
  static Result<RigAligner> create(const RigCalibration& calibration,
                                   const RectifyOptions& options = {});

  // Builds all cameras' maps for the given disparity (a few tens of ms), in
  // the geometry of mode(), each with its derivative with respect to the
  // disparity (withDerivative; measureDisparityDerivative) so that an offset
  // can be applied per set.
  // nullptr if disparityPx is not finite (or OpenCV fails, which a validated
  // calibration does not make it do).
  std::unique_ptr<MapSet> buildMaps(double disparityPx, bool withDerivative = true) const;
  // Whether camera i's map changes with the disparity (the reference's does not).
  bool movesWithDisparity(int i) const;
  // Where camera i's source shows output points, as a function of the
  // disparity, in the geometry of mode() (what the maps hold).
  SourceProbe sourceProbe(int i) const;

  // d = f·B/Z: disparity of flat ground at `altitudeM` (same unit as T) below
  // the rig, along the rectified optical axis. Caller passes Z > 0 (d > 0).
  double disparityForAltitude(double altitudeM) const;
  double altitudeForDisparity(double disparityPx) const;

  cv::Size outputSize() const { return outputSize_; }
  AlignMode mode() const { return reference_ ? AlignMode::kReference : AlignMode::kRectified; }
  // kReference: the builder of its maps; nullptr in kRectified.
  const ReferenceGeometry* referenceGeometry() const { return reference_.get(); }
  // How camera i's aligned image moves against the reference per pixel of
  // disparity error, in the output geometry: shiftPerPixel(i) in kRectified,
  // ReferenceGeometry::shiftPerPixel(i) in kReference. What the disparity
  // tracker measures along.
  cv::Vec2d alignedShiftPerPixel(int i) const;
  int cameraCount() const { return static_cast<int>(rectRotations_.size()); }
  double rectifiedFocalPx() const { return focalPx_; }
  double baseline() const { return baseline_; }  // |b_1| in the calibration's unit
  const RigCalibration& calibration() const { return calibration_; }
  // Rectification of camera i (for tools that need the geometry).
  const cv::Matx33d& rectRotation(int i) const { return rectRotations_[i]; }
  // New camera matrix of camera i at disparity 0.
  const cv::Matx33d& newCamera(int i) const { return newCameras_[i]; }
  // Principal point shift of camera i per pixel of disparity (camera 0: zero):
  // its baseline's in-plane components in the rectified frame over |b_1|, so
  // camera 1's is (+-1, 0) (or (0, +-1) for a vertical pair).
  const cv::Vec2d& shiftPerPixel(int i) const { return shiftPerPixel_[i]; }
  // Change of camera i's rectified focal length per pixel of disparity
  // (-b_i.z/|b_1|): a camera off the reference plane sees the ground at a
  // slightly different depth, hence at a slightly different scale. Zero for
  // cameras 0 and 1.
  double focalPerPixel(int i) const { return focalPerPixel_[i]; }

 private:
  cv::Matx33d shiftedCamera(int i, double disparityPx) const;  // new camera i at d
  std::unique_ptr<MapSet> buildRectifiedMaps(double disparityPx) const;

  RigCalibration calibration_;
  cv::Size outputSize_;
  double focalPx_ = 0.0;
  double baseline_ = 0.0;
  std::vector<cv::Matx33d> rectRotations_;
  std::vector<cv::Matx33d> newCameras_;
  std::vector<cv::Vec2d> shiftPerPixel_;
  std::vector<double> focalPerPixel_;
  std::shared_ptr<const ReferenceGeometry> reference_;  // kReference only; immutable
};

}  // namespace alignd
