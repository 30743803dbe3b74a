#pragma once

#include <cstddef>
#include <limits>
#include <vector>

#include <opencv2/core.hpp>

#include "daemon/align/calibration.h"
#include "daemon/align/rig_aligner.h"
#include "tools/simulate/ground_truth.h"

namespace alignd::eval {

// Summary of end-point errors in aligned (rectified) pixels.
struct EpeStats {
  double mean = std::numeric_limits<double>::quiet_NaN();
  double p95 = std::numeric_limits<double>::quiet_NaN();
  double max = std::numeric_limits<double>::quiet_NaN();
  std::size_t samples = 0;
};
EpeStats summarise(std::vector<float> errors);

// The geometric alignment error of one camera against the reference, for
// flat ground `plane` (in camera 0's frame), measured without looking at
// pixel values:
//
//   for each output pixel p of `region` (every `step` pixels in x and y), the
//   reference's map reads raw camera 0 at s0 and camera `camera`'s map reads
//   its raw image at si (the fixed-point positions cv::remap interpolates at).
//   The true rig (`truth`, through the simulator's ray-caster model: its
//   intrinsics, distortion and pose) says which ground points X0 and Xi
//   those raw positions see. Both are projected into the output frame of
//   `used`: the reference's rectified pinhole camera (rectified mode), or the
//   reference camera itself (reference-geometry mode: through its lens when
//   its image is passed through, else its pinhole K_0); the distance between
//   the two projections is the end-point error at p.
//
// `maps` must come from `used` (the calibration the aligner ran with, which
// may differ from the truth). Pixels whose source lies outside a raw image or
// whose ray misses the plane are skipped. Per-sample errors are appended to
// `errors` when it is not null.
EpeStats groundEndPointError(const RigCalibration& truth, const RigAligner& used,
                             const MapSet& maps, int camera, const sim::GroundPlane& plane,
                             cv::Rect region, int step = 4, std::vector<float>* errors = nullptr);

}  // namespace alignd::eval
