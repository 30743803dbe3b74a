// alignd-eval: measures an alignd session of a synthetic flight against the
// flight's ground truth: geometric end-point error of the alignment and SSIM
// over the valid overlap before and after alignment.

#include <cstdio>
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
  app.add_option("--session", session,
                 "session directory (holds index.csv), or an output root holding one session")
      ->required();
  app.add_option("--truth", truth, "the alignd-simulate output the session was replayed from")
      ->required();
  app.add_option("--calibration", calibration,
                 "calibration alignd aligned with (default: TRUTH/calibration.yml)");
  app.add_option("--alpha", options.alpha, "rectification alpha alignd used")
      ->check(CLI::Range(-1.0, 1.0));
  app.add_option("--step", options.step, "measure the end-point error every STEP pixels")
      ->check(CLI::Range(1, 64));
  app.add_flag("--json", json, "print the whole evaluation as JSON");
  CLI11_PARSE(app, argc, argv);
  options.session = session;
  options.truth = truth;
  options.calibration = calibration;

  alignd::Result<alignd::eval::SessionEvaluation> result = alignd::eval::evaluateSession(options);
  if (!result) {
    std::fprintf(stderr, "alignd-eval: %s\n", result.message().c_str());
    return 2;
  }
  const std::string text =
      json ? alignd::eval::formatJson(result.value()) : alignd::eval::formatSummary(result.value());
  std::fputs(text.c_str(), stdout);
  return 0;
}
