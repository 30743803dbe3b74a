// alignd-eval: measures an alignd session of a synthetic flight against the
// flight's ground truth: geometric end-point error of the alignment and SSIM
// over the valid overlap before and after alignment.

#include <cstdio>
#include <fstream>
#include <opencv2/core/utility.hpp>
#include <string>

#include <CLI/CLI.hpp>

#include "tools/eval/session_eval.h"

int main(int argc, char** argv) {
#if defined(__SANITIZE_THREAD__)
  // ThreadSanitizer build: OpenCV's worker pool (Debian's TBB) is not built
  // with TSan, so its hand-overs would be reported as races; run OpenCV's
  // loops on the calling thread and let TSan check alignd's own threads.
  cv::setNumThreads(1);
#endif
  CLI::App app{"Measures an alignd session against the ground truth of a synthetic flight"};
  alignd::eval::EvalOptions options;
  std::string session, truth, calibration;
  bool json = false;
  std::string csv;
  app.add_option("--session", session,
                 "session directory (holds index.csv), or an output root holding one session")
      ->required();
  app.add_option("--truth", truth, "the alignd-simulate output the session was replayed from")
      ->required();
  app.add_option("--calibration", calibration,
                 "calibration alignd aligned with (default: TRUTH/calibration.yml)");
  app.add_option("--alpha", options.alpha, "rectification alpha alignd used")
      ->check(CLI::Range(-1.0, 1.0));
  std::string alignMode = "rectified";
  app.add_option("--align-mode", alignMode, "output geometry alignd used: rectified or reference")
      ->check(CLI::IsMember({"rectified", "reference"}));
  app.add_option("--reference-passthrough-px", options.referencePassthroughPx,
                 "the reference passthrough threshold alignd used (default 0.1)")
      ->check(CLI::NonNegativeNumber);
  app.add_option("--step", options.step, "measure the end-point error every STEP pixels")
      ->check(CLI::Range(1, 64));
  app.add_flag("--json", json, "print the whole evaluation as JSON");
  app.add_option("--csv", csv,
                 "also write one line per set and camera to this file (seq, truth frame, "
                 "disparity in use and true, EPE mean and p95, SSIM after)");
  CLI11_PARSE(app, argc, argv);
  options.alignMode =
      alignMode == "reference" ? alignd::AlignMode::kReference : alignd::AlignMode::kRectified;
  options.session = session;
  options.truth = truth;
  options.calibration = calibration;

  alignd::Result<alignd::eval::SessionEvaluation> result = alignd::eval::evaluateSession(options);
  if (!result) {
    std::fprintf(stderr, "alignd-eval: %s\n", result.message().c_str());
    return 2;
  }
  if (!csv.empty()) {
    std::ofstream out(csv);
    out << "seq,truth_frame,camera,disparity_px,true_disparity_px,epe_mean_px,epe_p95_px,"
           "ssim_after\n";
    for (const alignd::eval::FrameEvaluation& f : result->frames) {
      for (std::size_t i = 0; i < f.epe.size(); ++i) {
        out << f.seq << ',' << f.truthFrame << ',' << i + 1 << ',' << f.disparityPx << ','
            << f.trueDisparityPx << ',' << f.epe[i].mean << ',' << f.epe[i].p95 << ','
            << f.ssimAfter[i] << '\n';
      }
    }
    out.close();
    if (!out) {
      std::fprintf(stderr, "alignd-eval: --csv '%s': cannot write\n", csv.c_str());
      return 2;
    }
  }
  const std::string text =
      json ? alignd::eval::formatJson(result.value()) : alignd::eval::formatSummary(result.value());
  std::fputs(text.c_str(), stdout);
  return 0;
}
