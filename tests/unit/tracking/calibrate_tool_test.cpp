// alignd-calibrate end to end: the real binary on chessboard pairs rendered by
// the real alignd-simulate, checked against the simulator's true rig.

#include <sys/wait.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <string>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "daemon/align/calibration.h"
#include "daemon/align/rig_aligner.h"
#include "tests/support/process.h"

namespace fs = std::filesystem;

namespace alignd {
namespace {

const std::string kBin = ALIGND_BINARY_DIR;
const std::string kCalibrate = kBin + "/tools/calibrate/alignd-calibrate";

struct ProcessRun {
  int exitCode = -1;
  std::string output;  // stdout and stderr
};

ProcessRun run(const std::string& command) {
  ProcessRun r;
  FILE* p = ::popen((command + " 2>&1").c_str(), "r");
  if (p == nullptr) return r;
  char buf[4096];
  std::size_t n = 0;
  while ((n = std::fread(buf, 1, sizeof buf, p)) > 0) r.output.append(buf, n);
  const int status = ::pclose(p);
  r.exitCode = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return r;
}

class CalibrateTool : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new fs::path(fs::temp_directory_path() /
                        ("alignd-calibrate-" + std::to_string(::getpid())));
    fs::create_directories(*dir_);
    // 14 chessboard pairs and one ground pair at 80 m, 960x768 (the board does not fit both views
    // of a smaller crop), one ray per pixel: the board's edges are not smoothed by supersampling,
    // an input no easier for the corner finder, and half the rendering time. Made once per build
    // directory and shared read-only by the test processes; what the tests write goes to dir_.
    flight_ = new fs::path(test::cachedFlight({"--frames", "1", "--altitude", "80", "--width",
                                               "960", "--height", "768", "--noise", "1",
                                               "--supersample", "1", "--chessboard-pairs", "14"}));
  }
  static void TearDownTestSuite() {
    std::error_code ec;
    fs::remove_all(*dir_, ec);
    delete dir_;
    delete flight_;
  }
  static std::string cam(int c) {
    return (*flight_ / "chessboard" / ("cam" + std::to_string(c))).string();
  }
  static fs::path* dir_;
  static fs::path* flight_;
};
fs::path* CalibrateTool::dir_ = nullptr;
fs::path* CalibrateTool::flight_ = nullptr;

TEST_F(CalibrateTool, RecoversTheSimulatedRig) {
  const std::string out = (*dir_ / "cal.yml").string();
  const ProcessRun r = run(kCalibrate + " --board 9x6 --square-size 0.02 --camera " + cam(0) +
                           " --camera " + cam(1) + " --out " + out);
  ASSERT_EQ(r.exitCode, 0) << r.output;
  EXPECT_NE(r.output.find("views used: 14 of 14"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("RMS reprojection error: camera 0"), std::string::npos);
  EXPECT_NE(r.output.find("epipolar error after rectification: mean"), std::string::npos);
  EXPECT_TRUE(fs::exists(*dir_ / "cal_preview.png"));
  EXPECT_FALSE(cv::imread((*dir_ / "cal_preview.png").string()).empty());

  Result<RigCalibration> got = loadCalibration(out);
  ASSERT_TRUE(got) << got.message();
  Result<RigCalibration> truth = loadCalibration((*flight_ / "calibration.yml").string());
  ASSERT_TRUE(truth) << truth.message();
  EXPECT_EQ(got->imageSize, truth->imageSize);
  const double baseline = cv::norm(got->T[1]);
  const double trueBaseline = cv::norm(truth->T[1]);
  EXPECT_NEAR(baseline / trueBaseline, 1.0, 0.005) << baseline << " vs " << trueBaseline;
  for (int c = 0; c < 2; ++c) {
    EXPECT_NEAR(got->cameras[c].K(0, 0) / truth->cameras[c].K(0, 0), 1.0, 0.005) << "camera " << c;
    EXPECT_NEAR(got->cameras[c].K(1, 1) / truth->cameras[c].K(1, 1), 1.0, 0.005) << "camera " << c;
  }

  // The ground pair rectified with the recovered calibration: no vertical
  // disparity left (phase correlation over the valid overlap).
  Result<RigAligner> aligner = RigAligner::create(got.value());
  ASSERT_TRUE(aligner) << aligner.message();
  std::unique_ptr<MapSet> maps = aligner->buildMaps(0.0);
  ASSERT_TRUE(maps);
  cv::Mat rect[2];
  for (int c = 0; c < 2; ++c) {
    const cv::Mat raw = cv::imread((*flight_ / ("cam" + std::to_string(c)) / "000000.png").string(),
                                   cv::IMREAD_UNCHANGED);
    ASSERT_FALSE(raw.empty());
    rect[c].create(raw.size(), raw.type());
    ASSERT_TRUE(maps->maps[static_cast<std::size_t>(c)].apply(raw, rect[c]));
  }
  cv::Mat a, b, hann;
  rect[0](maps->validOverlap).convertTo(a, CV_64F);
  rect[1](maps->validOverlap).convertTo(b, CV_64F);
  cv::createHanningWindow(hann, a.size(), CV_64F);
  const cv::Point2d shift = cv::phaseCorrelate(a, b, hann);
  EXPECT_LT(std::abs(shift.y), 0.2) << "shift " << shift;
  EXPECT_GT(std::abs(shift.x), 10.0) << "shift " << shift;  // the horizontal disparity is there
}

TEST_F(CalibrateTool, NamesAndSkipsViewsWithoutTheBoard) {
  const fs::path d0 = *dir_ / "blank0", d1 = *dir_ / "blank1";
  fs::create_directories(d0);
  fs::create_directories(d1);
  for (const fs::directory_entry& f : fs::directory_iterator(cam(0)))
    fs::copy(f.path(), d0 / f.path().filename());
  for (const fs::directory_entry& f : fs::directory_iterator(cam(1)))
    fs::copy(f.path(), d1 / f.path().filename());
  // A pair whose second image shows no board.
  cv::imwrite((d0 / "100.png").string(), cv::imread((d0 / "000.png").string()));
  cv::imwrite((d1 / "100.png").string(), cv::Mat(768, 960, CV_8UC1, cv::Scalar(128)));
  const std::string out = (*dir_ / "cal2.yml").string();
  const ProcessRun r = run(kCalibrate + " --board 9x6 --square-size 0.02 --camera " + d0.string() +
                           " --camera " + d1.string() + " --out " + out);
  ASSERT_EQ(r.exitCode, 0) << r.output;
  EXPECT_NE(r.output.find("100.png / 100.png: camera 0 found, camera 1 NOT FOUND  (skipped)"),
            std::string::npos)
      << r.output;
  EXPECT_NE(r.output.find("views used: 14 of 15"), std::string::npos) << r.output;
}

TEST_F(CalibrateTool, TooFewViewsIsAnErrorAndWritesNothing) {
  const std::string out = (*dir_ / "never.yml").string();
  const ProcessRun r = run(kCalibrate + " --board 9x6 --square-size 0.02 --camera " + cam(0) +
                           " --camera " + cam(1) + " --out " + out + " --min-views 20");
  EXPECT_EQ(r.exitCode, 1) << r.output;
  EXPECT_NE(r.output.find("found in both cameras in 14 of 14 pairs; at least 20"),
            std::string::npos)
      << r.output;
  EXPECT_FALSE(fs::exists(out));
  const ProcessRun bad = run(kCalibrate + " --board 9by6 --square-size 0.02 --camera " + cam(0) +
                             " --camera " + cam(1) + " --out " + out);
  EXPECT_EQ(bad.exitCode, 1);
  EXPECT_NE(bad.output.find("--board"), std::string::npos);
}

}  // namespace
}  // namespace alignd
