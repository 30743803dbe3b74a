#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include "daemon/core/status.h"
#include "tools/eval/ground_epe.h"

namespace alignd::eval {

struct EvalOptions {
  // A session directory written by alignd (holds index.csv), or an output root
  // holding exactly one such session.
  std::filesystem::path session;
  // The synthetic flight alignd replayed: calibration.yml (the true rig),
  // ground_truth.csv and the raw frames cam<i>/ (alignd-simulate's output).
  std::filesystem::path truth;
  // The calibration alignd aligned with; empty = <truth>/calibration.yml.
  std::filesystem::path calibration;
  double alpha = 0.0;  // the rectification alpha alignd used (its default is 0)
  // The output geometry alignd used (`align.mode`, --align-mode) and its
  // reference passthrough threshold: the maps and the EPE's frame follow it.
  AlignMode alignMode = AlignMode::kRectified;
  double referencePassthroughPx = RectifyOptions{}.referencePassthroughMaxPx;
  int step = 4;  // end-point error on every step-th pixel in x and y
};

// One aligned frame set against the ground truth, per non-reference camera i
// at index i - 1.
struct FrameEvaluation {
  std::uint64_t seq = 0;
  int truthFrame = 0;  // the frame column of ground_truth.csv
  double disparityPx = 0.0;
  double trueDisparityPx = 0.0;
  cv::Rect validOverlap;
  // Mean |aligned reference - raw reference remapped here| over the valid
  // overlap (DN): near 0 when the session was made from this flight with this
  // calibration.
  double referenceDifferenceDn = 0.0;
  // The same for each non-reference camera: its aligned frame against its raw
  // frame through its own maps at the row's disparity.
  std::vector<double> imageDifferenceDn;
  std::vector<EpeStats> epe;
  std::vector<double> ssimBefore;  // raw frames, over the valid overlap rectangle
  std::vector<double> ssimAfter;   // aligned frames, over the valid overlap
};

struct SessionEvaluation {
  std::filesystem::path sessionDir;
  int cameras = 0;
  std::vector<FrameEvaluation> frames;
  // Over all frames and cameras: EPE pooled over every sample, SSIM over the
  // per-frame values.
  EpeStats epe;
  double ssimBeforeMean = 0.0;
  double ssimAfterMean = 0.0;
  double ssimAfterMin = 0.0;
  double meanAlignMs = 0.0;  // the index's align_ms
};

// Reads the session (index.csv and the aligned files it names) and the truth
// (calibration, ground truth, raw frames), rebuilds the maps alignd used for
// each row's disparity_px, and measures every set. Errors name the file and
// the reason (a missing file, a row that matches no ground-truth frame, a
// size or camera-count mismatch, a camera's frame that is not its raw frame
// through its own maps at the row's disparity).
Result<SessionEvaluation> evaluateSession(const EvalOptions& options);

// A few lines for a person.
std::string formatSummary(const SessionEvaluation& evaluation);
// The whole evaluation as one JSON document (summary and per-frame values).
std::string formatJson(const SessionEvaluation& evaluation);

}  // namespace alignd::eval
