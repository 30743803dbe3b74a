// alignd-calibrate end to end: the real binary on chessboard and ChArUco pairs
// rendered by the real alignd-simulate, checked against the simulator's true
// rig.

#include <sys/wait.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <regex>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "daemon/align/calibration.h"
#include "daemon/align/rig_aligner.h"
#include "tests/support/paths.h"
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
    // 14 chessboard pairs, 14 ChArUco pairs (10x7 squares of 2 cm, 1.5 cm DICT_4X4_50 markers)
    // and one ground pair at 80 m, 960x768 (the board does not fit both views of a smaller crop),
    // one ray per pixel: the chessboard's edges are not smoothed by supersampling, an input no
    // easier for the corner finder, and half the rendering time (the ChArUco texture is averaged
    // over each pixel's footprint by the renderer: its corners lie closer to the markers than a
    // chessboard corner's refinement window reaches, and point-sampled edges left them ~0.3 px
    // of noise, too much for the rectification bound). Made once per build directory and
    // shared read-only by the test processes; what the tests write goes to dir_.
    flight_ = new fs::path(test::cachedFlight(
        {"--frames", "1", "--altitude", "80", "--width", "960", "--height", "768", "--noise", "1",
         "--supersample", "1", "--chessboard-pairs", "14", "--charuco-pairs", "14"}));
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
  static std::string charucoCam(int c) {
    return (*flight_ / "charuco" / ("cam" + std::to_string(c))).string();
  }
  static std::string charucoArgs() {
    return " --board 10x7 --square-size 0.02 --charuco DICT_4X4_50 --marker-size 0.015";
  }
  static fs::path* dir_;
  static fs::path* flight_;
};
fs::path* CalibrateTool::dir_ = nullptr;
fs::path* CalibrateTool::flight_ = nullptr;

// The calibration at `path` against the simulator's true rig: image size,
// baseline (within 0.5 %), focal lengths (within `focalTolerance`), and the
// ground pair rectified with it has no vertical disparity left.
void expectRigRecovered(const fs::path& flight, const std::string& path, double focalTolerance) {
  Result<RigCalibration> got = loadCalibration(path);
  ASSERT_TRUE(got) << got.message();
  Result<RigCalibration> truth = loadCalibration((flight / "calibration.yml").string());
  ASSERT_TRUE(truth) << truth.message();
  EXPECT_EQ(got->imageSize, truth->imageSize);
  const double baseline = cv::norm(got->T[1]);
  const double trueBaseline = cv::norm(truth->T[1]);
  EXPECT_NEAR(baseline / trueBaseline, 1.0, 0.005) << baseline << " vs " << trueBaseline;
  for (int c = 0; c < 2; ++c) {
    EXPECT_NEAR(got->cameras[c].K(0, 0) / truth->cameras[c].K(0, 0), 1.0, focalTolerance)
        << "camera " << c;
    EXPECT_NEAR(got->cameras[c].K(1, 1) / truth->cameras[c].K(1, 1), 1.0, focalTolerance)
        << "camera " << c;
  }

  // The ground pair rectified with the recovered calibration: no vertical
  // disparity left (phase correlation over the valid overlap).
  Result<RigAligner> aligner = RigAligner::create(got.value());
  ASSERT_TRUE(aligner) << aligner.message();
  std::unique_ptr<MapSet> maps = aligner->buildMaps(0.0);
  ASSERT_TRUE(maps);
  cv::Mat rect[2];
  for (int c = 0; c < 2; ++c) {
    const cv::Mat raw = cv::imread((flight / ("cam" + std::to_string(c)) / "000000.png").string(),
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
  std::printf(
      "%s: baseline %.6f (true %.6f, %+.3f %%), rectified ground pair shift (%.3f, %.4f) px\n",
      path.c_str(), baseline, trueBaseline, 100.0 * (baseline / trueBaseline - 1.0), shift.x,
      shift.y);
}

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
  expectRigRecovered(*flight_, out, 0.005);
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

// Camera `camera`'s image of board points (the simulator's ChArUco board
// frame) in ChArUco view `view`, through the true rig and board pose.
std::vector<cv::Point> projectBoard(const fs::path& flight, int view, int camera,
                                    const std::vector<cv::Point3d>& boardPoints) {
  Result<RigCalibration> rig = loadCalibration((flight / "calibration.yml").string());
  EXPECT_TRUE(rig) << rig.message();
  if (!rig) return {};
  cv::FileStorage fs((flight / "charuco" / "board.yml").string(), cv::FileStorage::READ);
  cv::Mat r, t;
  fs["poses"][view]["R"] >> r;
  fs["poses"][view]["t"] >> t;
  const auto c = static_cast<std::size_t>(camera);
  const cv::Matx33d rc = rig->R[c] * cv::Matx33d(r);
  const cv::Vec3d tc = rig->R[c] * cv::Vec3d(t) + rig->T[c];
  cv::Vec3d rvec;
  cv::Rodrigues(rc, rvec);
  std::vector<cv::Point2d> px;
  cv::projectPoints(boardPoints, rvec, tc, cv::Mat(rig->cameras[c].K), rig->cameras[c].D, px);
  std::vector<cv::Point> out;
  for (const cv::Point2d& p : px) out.emplace_back(cvRound(p.x), cvRound(p.y));
  return out;
}

// A rectangle of the board frame, [x0, x1] x [y0, y1] in squares of 2 cm.
std::vector<cv::Point3d> boardRect(double x0, double y0, double x1, double y1) {
  const double sq = 0.02;
  return {
      {x0 * sq, y0 * sq, 0}, {x1 * sq, y0 * sq, 0}, {x1 * sq, y1 * sq, 0}, {x0 * sq, y1 * sq, 0}};
}

// The per-view line of a ChArUco run: corners per camera, common, and the rest.
struct ViewLine {
  int corners0 = -1, corners1 = -1, common = -1;
  std::string rest;
  std::string line;
};
ViewLine viewLine(const std::string& output, const std::string& name) {
  const std::regex re(name + " / " + name +
                      R"(: camera 0 (\d+) corners, camera 1 (\d+) corners, (\d+) common([^\n]*))");
  std::smatch m;
  ViewLine v;
  if (std::regex_search(output, m, re)) {
    v.corners0 = std::stoi(m[1]);
    v.corners1 = std::stoi(m[2]);
    v.common = std::stoi(m[3]);
    v.rest = m[4];
    v.line = m[0];
  }
  return v;
}

TEST_F(CalibrateTool, RecoversTheSimulatedRigFromCharuco) {
  const std::string out = (*dir_ / "charuco.yml").string();
  const ProcessRun r = run(kCalibrate + charucoArgs() + " --camera " + charucoCam(0) +
                           " --camera " + charucoCam(1) + " --out " + out);
  ASSERT_EQ(r.exitCode, 0) << r.output;
  EXPECT_NE(r.output.find("views used: 14 of 14"), std::string::npos) << r.output;
  // The whole board in view: every one of its 9 x 6 inner corners, in both cameras.
  const ViewLine first = viewLine(r.output, "000.png");
  EXPECT_EQ(first.common, 54) << r.output;
  EXPECT_NE(r.output.find("RMS reprojection error: camera 0"), std::string::npos);
  EXPECT_NE(r.output.find("epipolar error after rectification: mean"), std::string::npos);
  EXPECT_FALSE(cv::imread((*dir_ / "charuco_preview.png").string()).empty());
  // The focal length of this narrow (5.8 degree) view is weakly determined by boards 3-6 m away
  // (it trades against their distance) and these board poses pin it less well than the
  // chessboard's: it is held to 3 %, the baseline and the rectification, what alignd's maps are
  // made of, to the issue's bounds.
  expectRigRecovered(*flight_, out, 0.03);
}

TEST_F(CalibrateTool, UsesPartlyVisibleCharucoBoardsAndSkipsViewsWithTooFewCorners) {
  const fs::path d0 = *dir_ / "charuco-cut0", d1 = *dir_ / "charuco-cut1";
  fs::create_directories(d0);
  fs::create_directories(d1);
  for (const fs::directory_entry& f : fs::directory_iterator(charucoCam(0)))
    fs::copy(f.path(), d0 / f.path().filename());
  for (const fs::directory_entry& f : fs::directory_iterator(charucoCam(1)))
    fs::copy(f.path(), d1 / f.path().filename());
  const cv::Scalar grey(128);
  // View 0: camera 1 shows no board.
  cv::imwrite((d1 / "000.png").string(), cv::Mat(768, 960, CV_8UC1, grey));
  // View 1: camera 1 sees only the left half of the board (squares 0-4 and half of 5): its
  // corners in columns 1-4, 4 x 6 = 24 of them, are the most that can be common.
  {
    cv::Mat img = cv::imread((d1 / "001.png").string(), cv::IMREAD_UNCHANGED);
    cv::fillConvexPoly(img, projectBoard(*flight_, 1, 1, boardRect(5.5, -2, 12, 9)), grey);
    cv::imwrite((d1 / "001.png").string(), img);
  }
  // Camera 1 of `view` sees only the board rectangle given (in squares).
  const auto keepOnly = [&](int view, const std::vector<cv::Point3d>& rect) {
    const std::string name = (d1 / cv::format("%03d.png", view)).string();
    const cv::Mat img = cv::imread(name, cv::IMREAD_UNCHANGED);
    cv::Mat window(img.size(), CV_8UC1, cv::Scalar(0));
    cv::fillConvexPoly(window, projectBoard(*flight_, view, 1, rect), cv::Scalar(255));
    cv::Mat cut(img.size(), img.type(), grey);
    img.copyTo(cut, window);
    cv::imwrite(name, cut);
  };
  // View 2: only the four squares around inner corner (5, 3): two markers, one corner.
  keepOnly(2, boardRect(3.95, 1.95, 6.05, 4.05));
  // View 3: only square rows 2 and 3: their markers give the 9 corners of row 3, on one line.
  keepOnly(3, boardRect(-2, 1.95, 12, 4.05));
  const std::string out = (*dir_ / "charuco-cut.yml").string();
  const ProcessRun r = run(kCalibrate + charucoArgs() + " --camera " + d0.string() + " --camera " +
                           d1.string() + " --out " + out);
  ASSERT_EQ(r.exitCode, 0) << r.output;

  const ViewLine blank = viewLine(r.output, "000.png");
  EXPECT_EQ(blank.corners1, 0) << r.output;
  EXPECT_EQ(blank.common, 0) << r.output;
  EXPECT_EQ(blank.rest, "  (fewer than 6: skipped)") << r.output;

  const ViewLine half = viewLine(r.output, "001.png");
  EXPECT_EQ(half.corners0, 54) << r.output;
  EXPECT_LE(half.corners1, 24) << r.output;
  EXPECT_GE(half.common, 12) << r.output;
  EXPECT_LE(half.common, 24) << r.output;
  EXPECT_EQ(half.rest, "") << r.output;  // used

  const ViewLine window = viewLine(r.output, "002.png");
  EXPECT_GE(window.corners1, 0) << r.output;
  EXPECT_LT(window.common, 6) << r.output;
  EXPECT_EQ(window.rest, "  (fewer than 6: skipped)") << r.output;

  const ViewLine row = viewLine(r.output, "003.png");
  EXPECT_GE(row.common, 6) << r.output;
  EXPECT_LE(row.common, 9) << r.output;
  EXPECT_EQ(row.rest, "  (all on one line: skipped)") << r.output;
  std::printf("%s\n%s\n%s\n%s\n", blank.line.c_str(), half.line.c_str(), window.line.c_str(),
              row.line.c_str());

  EXPECT_NE(r.output.find("views used: 11 of 14"), std::string::npos) << r.output;
  expectRigRecovered(*flight_, out, 0.03);
}

TEST_F(CalibrateTool, RejectsBadCharucoArgumentsAndWritesNothing) {
  const std::string out = (*dir_ / "never-charuco.yml").string();
  const std::string cams = " --camera " + charucoCam(0) + " --camera " + charucoCam(1);
  const ProcessRun unknown = run(
      kCalibrate + " --board 10x7 --square-size 0.02 --charuco DICT_4X4_51 --marker-size 0.015" +
      cams + " --out " + out);
  EXPECT_EQ(unknown.exitCode, 1) << unknown.output;
  EXPECT_NE(unknown.output.find("--charuco: unknown dictionary 'DICT_4X4_51'"), std::string::npos)
      << unknown.output;
  EXPECT_NE(unknown.output.find("DICT_4X4_50"), std::string::npos) << unknown.output;

  const ProcessRun noMarker =
      run(kCalibrate + " --board 10x7 --square-size 0.02 --charuco DICT_4X4_50" + cams + " --out " +
          out);
  EXPECT_EQ(noMarker.exitCode, 1) << noMarker.output;
  EXPECT_NE(noMarker.output.find("--marker-size is required with --charuco"), std::string::npos)
      << noMarker.output;

  const ProcessRun bigMarker =
      run(kCalibrate + " --board 10x7 --square-size 0.02 --charuco DICT_4X4_50 --marker-size 0.02" +
          cams + " --out " + out);
  EXPECT_EQ(bigMarker.exitCode, 1) << bigMarker.output;
  EXPECT_NE(bigMarker.output.find("a marker must be smaller than its square"), std::string::npos)
      << bigMarker.output;

  // Three pairs, four wanted.
  const fs::path f0 = *dir_ / "charuco-few0", f1 = *dir_ / "charuco-few1";
  fs::create_directories(f0);
  fs::create_directories(f1);
  for (const char* name : {"000.png", "001.png", "002.png"}) {
    fs::copy(fs::path(charucoCam(0)) / name, f0 / name);
    fs::copy(fs::path(charucoCam(1)) / name, f1 / name);
  }
  const ProcessRun tooFew = run(kCalibrate + charucoArgs() + " --camera " + f0.string() +
                                " --camera " + f1.string() + " --out " + out + " --min-views 4");
  EXPECT_EQ(tooFew.exitCode, 1) << tooFew.output;
  EXPECT_NE(tooFew.output.find("board 10x7 (ChArUco, DICT_4X4_50) seen in both cameras with at "
                               "least 6 common corners in 3 of 3 pairs; at least 4"),
            std::string::npos)
      << tooFew.output;
  EXPECT_FALSE(fs::exists(out));
}

}  // namespace
}  // namespace alignd
