// alignd-calibrate: stereo calibration of a two-camera rig from pairs of
// chessboard or ChArUco images, written as the calibration YAML that alignd
// loads.
//
//   alignd-calibrate --board 9x6 --square-size 0.02 --camera DIR0 --camera DIR1 --out cal.yml
//   alignd-calibrate --board 10x7 --square-size 0.02 --charuco DICT_4X4_50 --marker-size 0.015
//                    --camera DIR0 --camera DIR1 --out cal.yml
//
// For a chessboard, --board counts inner corners (per row x per column) and
// a view is used when the whole board is found in both cameras. With
// --charuco DICT (an OpenCV dictionary name such as DICT_4X4_50 or
// DICT_APRILTAG_36h11) the board is a ChArUco board as cv::aruco::CharucoBoard
// describes it: --board counts squares (per row x per column), --marker-size
// is the marker side in the unit of --square-size. Markers are detected
// (cv::aruco::detectMarkers), the corners between them interpolated
// (cv::aruco::interpolateCornersCharuco), and a view is used with the corners
// seen in both cameras (matched by id), so a partly visible or partly hidden
// board still counts when at least kMinCommonCorners (6) of them, not all on one
// line, are common to both.
//
// The images of the two directories are paired in name order. Per view it
// reports what was found in each camera (a view that is not usable is named
// and skipped), then the RMS reprojection error of each camera and of the
// stereo fit, and the mean vertical disparity of the corners after
// rectification (the epipolar error alignd's maps would keep). A rectified
// preview of the first used pair with horizontal guide lines is written next
// to the output. Exit 0 on success, 1 on any error including a bad --board
// or --charuco value (nothing is written then); CLI11's own codes for a
// malformed command line.

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <string>
#include <utility>
#include <vector>

#include <CLI/CLI.hpp>
#include <opencv2/aruco.hpp>
#include <opencv2/aruco/charuco.hpp>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "daemon/align/calibration.h"

namespace fs = std::filesystem;

namespace {

// Fewest ChArUco corners a view must share between the cameras to be used.
constexpr int kMinCommonCorners = 6;

int fail(const std::string& message) {
  std::fprintf(stderr, "alignd-calibrate: %s\n", message.c_str());
  return 1;
}

bool isImage(const fs::path& p) {
  std::string ext = p.extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(),
                 [](unsigned char c) { return std::tolower(c); });
  for (const char* e : {".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp", ".pgm", ".ppm"}) {
    if (ext == e) return true;
  }
  return false;
}

// Image files of a directory, sorted by name.
alignd::Result<std::vector<fs::path>> listImages(const std::string& dir) {
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) {
    return alignd::Status::error("--camera '" + dir + "': not a directory");
  }
  std::vector<fs::path> files;
  for (const fs::directory_entry& e : fs::directory_iterator(dir, ec)) {
    if (e.is_regular_file() && isImage(e.path())) files.push_back(e.path());
  }
  if (ec) return alignd::Status::error("--camera '" + dir + "': " + ec.message());
  std::sort(files.begin(), files.end());
  return files;
}

// 8-bit grey for the corner detector (16-bit images are scaled by their range).
cv::Mat toGrey8(const cv::Mat& img) {
  cv::Mat grey = img;
  if (img.channels() == 3) cv::cvtColor(img, grey, cv::COLOR_BGR2GRAY);
  if (grey.depth() == CV_8U) return grey;
  double lo = 0.0, hi = 0.0;
  cv::minMaxLoc(grey, &lo, &hi);
  cv::Mat out;
  grey.convertTo(out, CV_8U, hi > lo ? 255.0 / (hi - lo) : 1.0,
                 hi > lo ? -lo * 255.0 / (hi - lo) : 0.0);
  return out;
}

bool findCorners(const cv::Mat& grey, cv::Size board, std::vector<cv::Point2f>* corners) {
  const int flags = cv::CALIB_CB_ADAPTIVE_THRESH | cv::CALIB_CB_NORMALIZE_IMAGE;
  if (!cv::findChessboardCorners(grey, board, *corners, flags)) return false;
  // Refine in a window of about a third of a square (at least 2, at most 11 px).
  double square = 0.0;
  for (int r = 0; r < board.height; ++r) {
    for (int c = 0; c + 1 < board.width; ++c) {
      square += cv::norm((*corners)[r * board.width + c + 1] - (*corners)[r * board.width + c]);
    }
  }
  square /= board.height * (board.width - 1);
  const int half = std::clamp(static_cast<int>(square / 3.0), 2, 11);
  cv::cornerSubPix(grey, *corners, cv::Size(half, half), cv::Size(-1, -1),
                   cv::TermCriteria(cv::TermCriteria::EPS + cv::TermCriteria::COUNT, 100, 1e-4));
  return true;
}

// OpenCV's predefined ArUco dictionaries by the names of their enum.
const std::vector<std::pair<std::string, cv::aruco::PREDEFINED_DICTIONARY_NAME>>& dictionaries() {
  using namespace cv::aruco;
  static const std::vector<std::pair<std::string, PREDEFINED_DICTIONARY_NAME>> names = {
      {"DICT_4X4_50", DICT_4X4_50},
      {"DICT_4X4_100", DICT_4X4_100},
      {"DICT_4X4_250", DICT_4X4_250},
      {"DICT_4X4_1000", DICT_4X4_1000},
      {"DICT_5X5_50", DICT_5X5_50},
      {"DICT_5X5_100", DICT_5X5_100},
      {"DICT_5X5_250", DICT_5X5_250},
      {"DICT_5X5_1000", DICT_5X5_1000},
      {"DICT_6X6_50", DICT_6X6_50},
      {"DICT_6X6_100", DICT_6X6_100},
      {"DICT_6X6_250", DICT_6X6_250},
      {"DICT_6X6_1000", DICT_6X6_1000},
      {"DICT_7X7_50", DICT_7X7_50},
      {"DICT_7X7_100", DICT_7X7_100},
      {"DICT_7X7_250", DICT_7X7_250},
      {"DICT_7X7_1000", DICT_7X7_1000},
      {"DICT_ARUCO_ORIGINAL", DICT_ARUCO_ORIGINAL},
      {"DICT_APRILTAG_16h5", DICT_APRILTAG_16h5},
      {"DICT_APRILTAG_25h9", DICT_APRILTAG_25h9},
      {"DICT_APRILTAG_36h10", DICT_APRILTAG_36h10},
      {"DICT_APRILTAG_36h11", DICT_APRILTAG_36h11}};
  return names;
}

// The calibration target: a chessboard, or a ChArUco board when `charuco` is
// set. Object points are indexed by corner id (a chessboard's corners in
// findChessboardCorners' order).
struct Target {
  cv::Size size;  // chessboard: inner corners; ChArUco: squares
  std::vector<cv::Point3f> objectPoints;
  cv::Ptr<cv::aruco::CharucoBoard> charuco;
  cv::Ptr<cv::aruco::DetectorParameters> markerParams;
};

// What one image shows of the target: corner positions with their ids.
struct Detection {
  bool found = false;  // chessboard: the whole board; ChArUco: any corner
  std::vector<cv::Point2f> corners;
  std::vector<int> ids;
};

Detection detect(const Target& target, const cv::Mat& grey) {
  Detection d;
  if (target.charuco.empty()) {
    d.found = findCorners(grey, target.size, &d.corners);
    if (d.found) {
      for (int i = 0; i < static_cast<int>(d.corners.size()); ++i) d.ids.push_back(i);
    }
    return d;
  }
  std::vector<std::vector<cv::Point2f>> markers;
  std::vector<int> markerIds;
  cv::aruco::detectMarkers(grey, target.charuco->dictionary, markers, markerIds,
                           target.markerParams);
  // A board holds each marker once: an id seen twice is a false detection
  // (of one copy or both), and a corner built on it could be tens of pixels
  // off. Drop every copy.
  {
    std::vector<std::vector<cv::Point2f>> unique;
    std::vector<int> uniqueIds;
    for (std::size_t i = 0; i < markerIds.size(); ++i) {
      if (std::count(markerIds.begin(), markerIds.end(), markerIds[i]) > 1) continue;
      unique.push_back(markers[i]);
      uniqueIds.push_back(markerIds[i]);
    }
    markers = std::move(unique);
    markerIds = std::move(uniqueIds);
  }
  if (!markerIds.empty()) {
    cv::aruco::interpolateCornersCharuco(markers, markerIds, grey, target.charuco, d.corners,
                                         d.ids);
  }
  // OpenCV 4.6 refines the interpolated corners only to 0.1 px (its default
  // cornerRefinementMinAccuracy, not settable there) and leaves them half a
  // pixel off; refine them again as tightly as the chessboard corners, in a
  // window that stays clear of the markers: a little over half the distance
  // to the nearest marker corner (which lies on the window's diagonal).
  for (cv::Point2f& corner : d.corners) {
    double nearest = 1e30;
    for (const std::vector<cv::Point2f>& marker : markers) {
      for (const cv::Point2f& p : marker) nearest = std::min(nearest, cv::norm(p - corner));
    }
    const int half = std::clamp(static_cast<int>(0.6 * nearest), 2, 11);
    std::vector<cv::Point2f> one = {corner};
    cv::cornerSubPix(grey, one, cv::Size(half, half), cv::Size(-1, -1),
                     cv::TermCriteria(cv::TermCriteria::EPS + cv::TermCriteria::COUNT, 100, 1e-4));
    corner = one.front();
  }
  d.found = !d.ids.empty();
  return d;
}

// The corners of a view seen in both cameras, matched by id, with their
// object points.
void commonCorners(const Target& target, const Detection& a, const Detection& b,
                   std::vector<cv::Point3f>* object, std::vector<cv::Point2f>* pa,
                   std::vector<cv::Point2f>* pb, std::vector<int>* ids) {
  std::vector<int> indexInB(target.objectPoints.size(), -1);
  for (std::size_t i = 0; i < b.ids.size(); ++i) {
    indexInB[static_cast<std::size_t>(b.ids[i])] = static_cast<int>(i);
  }
  for (std::size_t i = 0; i < a.ids.size(); ++i) {
    const int j = indexInB[static_cast<std::size_t>(a.ids[i])];
    if (j < 0) continue;
    object->push_back(target.objectPoints[static_cast<std::size_t>(a.ids[i])]);
    pa->push_back(a.corners[i]);
    pb->push_back(b.corners[static_cast<std::size_t>(j)]);
    ids->push_back(a.ids[i]);
  }
}

// Two rectified images side by side with horizontal guide lines every 32 rows:
// a feature must lie on the same line in both halves.
cv::Mat preview(const cv::Mat& left, const cv::Mat& right) {
  cv::Mat canvas(left.rows, left.cols * 2, CV_8UC3);
  cv::Mat l8 = toGrey8(left), r8 = toGrey8(right);
  cv::cvtColor(l8, canvas(cv::Rect(0, 0, left.cols, left.rows)), cv::COLOR_GRAY2BGR);
  cv::cvtColor(r8, canvas(cv::Rect(left.cols, 0, left.cols, left.rows)), cv::COLOR_GRAY2BGR);
  for (int y = 16; y < canvas.rows; y += 32) {
    cv::line(canvas, {0, y}, {canvas.cols - 1, y}, cv::Scalar(0, 255, 0), 1);
  }
  cv::line(canvas, {left.cols, 0}, {left.cols, canvas.rows - 1}, cv::Scalar(0, 0, 255), 1);
  return canvas;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"Stereo calibration of a two-camera rig from chessboard or ChArUco image pairs"};
  std::string boardText;
  double square = 0.0;
  std::string dictionaryName;
  double markerSize = 0.0;
  std::vector<std::string> cameras;
  std::string outPath;
  std::string previewPath;
  int minViews = 8;
  bool fixK3 = true;
  app.add_option("--board", boardText,
                 "chessboard: INNER CORNERS per row x per column, e.g. 9x6; with --charuco: "
                 "SQUARES per row x per column as cv::aruco::CharucoBoard counts them, e.g. 10x7")
      ->required();
  app.add_option("--square-size", square, "square side in the unit T is wanted in (e.g. metres)")
      ->required()
      ->check(CLI::PositiveNumber);
  auto* charucoOption = app.add_option(
      "--charuco", dictionaryName,
      "the board is a ChArUco board with markers of this OpenCV dictionary, e.g. DICT_4X4_50");
  app.add_option("--marker-size", markerSize,
                 "ChArUco marker side, in the unit of --square-size (required with --charuco)")
      ->check(CLI::PositiveNumber)
      ->needs(charucoOption);
  app.add_option("--camera", cameras, "image directory of a camera (reference first), twice")
      ->required()
      ->expected(2);
  app.add_option("--out", outPath, "calibration YAML to write")->required();
  app.add_option("--preview", previewPath, "rectified preview image (default: <out>_preview.png)");
  app.add_option("--min-views", minViews,
                 "fewest usable pairs (chessboard found in both cameras, or ChArUco corners common "
                 "to both)")
      ->check(CLI::Range(3, 100000));
  app.add_flag("!--free-k3", fixK3, "also estimate the radial k3 term (wide-angle lenses)");
  CLI11_PARSE(app, argc, argv);

  const bool charuco = !dictionaryName.empty();
  int cols = 0, rows = 0;
  char tail = 0;
  if (std::sscanf(boardText.c_str(), "%dx%d%c", &cols, &rows, &tail) != 2 || cols < 2 || rows < 2) {
    return fail("--board: expected COLSxROWS " +
                std::string(charuco ? "squares" : "inner corners") + " (both >= 2), got '" +
                boardText + "'");
  }
  Target target;
  target.size = cv::Size(cols, rows);
  if (!charuco) {
    for (int r = 0; r < rows; ++r) {
      for (int c = 0; c < cols; ++c) {
        target.objectPoints.emplace_back(static_cast<float>(c * square),
                                         static_cast<float>(r * square), 0.f);
      }
    }
  } else {
    const auto& known = dictionaries();
    const auto it = std::find_if(known.begin(), known.end(),
                                 [&](const auto& d) { return d.first == dictionaryName; });
    if (it == known.end()) {
      std::string names;
      for (const auto& d : known) names += (names.empty() ? "" : ", ") + d.first;
      return fail("--charuco: unknown dictionary '" + dictionaryName + "'; OpenCV's are " + names);
    }
    if (app.count("--marker-size") == 0) return fail("--marker-size is required with --charuco");
    if (!(markerSize < square)) {
      return fail("--marker-size " + std::to_string(markerSize) +
                  ": a marker must be smaller than its square (--square-size " +
                  std::to_string(square) + ")");
    }
    if ((cols - 1) * (rows - 1) < kMinCommonCorners) {
      return fail("--board " + boardText + ": a ChArUco board of " + boardText + " squares has " +
                  std::to_string((cols - 1) * (rows - 1)) + " inner corners; at least " +
                  std::to_string(kMinCommonCorners) + " are needed");
    }
    const cv::Ptr<cv::aruco::Dictionary> dictionary =
        cv::aruco::getPredefinedDictionary(it->second);
    const int markersNeeded = cols * rows / 2;
    if (dictionary->bytesList.rows < markersNeeded) {
      return fail("--charuco " + dictionaryName + ": holds " +
                  std::to_string(dictionary->bytesList.rows) + " markers, a board of " + boardText +
                  " squares needs " + std::to_string(markersNeeded));
    }
    target.charuco = cv::aruco::CharucoBoard::create(cols, rows, static_cast<float>(square),
                                                     static_cast<float>(markerSize), dictionary);
    target.objectPoints = target.charuco->chessboardCorners;
    target.markerParams = cv::aruco::DetectorParameters::create();
  }
  const std::string boardName =
      charuco ? boardText + " (ChArUco, " + dictionaryName + ")" : boardText;
  if (previewPath.empty()) {
    const fs::path out(outPath);
    previewPath = (out.parent_path() / (out.stem().string() + "_preview.png")).string();
  }

  std::vector<std::vector<fs::path>> files;
  for (const std::string& dir : cameras) {
    alignd::Result<std::vector<fs::path>> listed = listImages(dir);
    if (!listed) return fail(listed.message());
    if (listed->empty()) return fail("--camera '" + dir + "': no images");
    files.push_back(std::move(listed).value());
  }
  if (files[0].size() != files[1].size()) {
    return fail("--camera: '" + cameras[0] + "' holds " + std::to_string(files[0].size()) +
                " images but '" + cameras[1] + "' holds " + std::to_string(files[1].size()) +
                "; pairs are made in name order, so the counts must match");
  }

  cv::Size imageSize;
  std::vector<std::vector<cv::Point3f>> object;
  std::vector<std::vector<cv::Point2f>> points[2];
  std::vector<std::size_t> used;
  for (std::size_t v = 0; v < files[0].size(); ++v) {
    Detection found[2];
    for (int c = 0; c < 2; ++c) {
      const fs::path& file = files[static_cast<std::size_t>(c)][v];
      const cv::Mat img = cv::imread(file.string(), cv::IMREAD_UNCHANGED);
      if (img.empty()) return fail(file.string() + ": cannot read image");
      if (imageSize.empty()) imageSize = img.size();
      if (img.size() != imageSize) {
        return fail(file.string() + ": image is " + std::to_string(img.cols) + "x" +
                    std::to_string(img.rows) + ", the others " + std::to_string(imageSize.width) +
                    "x" + std::to_string(imageSize.height));
      }
      found[c] = detect(target, toGrey8(img));
    }
    std::vector<cv::Point3f> viewObject;
    std::vector<cv::Point2f> viewPoints[2];
    std::vector<int> viewIds;
    commonCorners(target, found[0], found[1], &viewObject, &viewPoints[0], &viewPoints[1],
                  &viewIds);
    bool ok = false;
    if (!charuco) {
      ok = found[0].found && found[1].found;
      std::printf("view %3zu  %s / %s: camera 0 %s, camera 1 %s%s\n", v,
                  files[0][v].filename().c_str(), files[1][v].filename().c_str(),
                  found[0].found ? "found" : "NOT FOUND", found[1].found ? "found" : "NOT FOUND",
                  ok ? "" : "  (skipped)");
    } else {
      const int common = static_cast<int>(viewIds.size());
      const bool enough = common >= kMinCommonCorners;
      const bool collinear =
          enough && cv::aruco::testCharucoCornersCollinear(target.charuco, viewIds);
      ok = enough && !collinear;
      std::string verdict;
      if (!enough) verdict = "  (fewer than " + std::to_string(kMinCommonCorners) + ": skipped)";
      if (collinear) verdict = "  (all on one line: skipped)";
      std::printf("view %3zu  %s / %s: camera 0 %zu corners, camera 1 %zu corners, %d common%s\n",
                  v, files[0][v].filename().c_str(), files[1][v].filename().c_str(),
                  found[0].ids.size(), found[1].ids.size(), common, verdict.c_str());
    }
    if (!ok) continue;
    object.push_back(std::move(viewObject));
    points[0].push_back(std::move(viewPoints[0]));
    points[1].push_back(std::move(viewPoints[1]));
    used.push_back(v);
  }
  if (static_cast<int>(used.size()) < minViews) {
    const std::string usable = charuco
                                   ? " seen in both cameras with at least " +
                                         std::to_string(kMinCommonCorners) + " common corners in "
                                   : " found in both cameras in ";
    return fail("board " + boardName + usable + std::to_string(used.size()) + " of " +
                std::to_string(files[0].size()) + " pairs; at least " + std::to_string(minViews) +
                " are needed (--min-views)");
  }

  const int distortionFlags = cv::CALIB_FIX_K3 * (fixK3 ? 1 : 0);
  cv::Mat K[2], D[2];
  double rms[2];
  try {
    for (int c = 0; c < 2; ++c) {
      std::vector<cv::Mat> rvecs, tvecs;
      K[c] = cv::Mat::eye(3, 3, CV_64F);
      D[c] = cv::Mat::zeros(1, 5, CV_64F);
      rms[c] = cv::calibrateCamera(object, points[c], imageSize, K[c], D[c], rvecs, tvecs,
                                   distortionFlags);
    }
  } catch (const cv::Exception& e) {
    return fail("calibrateCamera failed: " + e.err);
  }
  cv::Mat R, T, E, F;
  double stereoRms = 0.0;
  try {
    stereoRms = cv::stereoCalibrate(
        object, points[0], points[1], K[0], D[0], K[1], D[1], imageSize, R, T, E, F,
        cv::CALIB_USE_INTRINSIC_GUESS | distortionFlags,
        cv::TermCriteria(cv::TermCriteria::COUNT + cv::TermCriteria::EPS, 200, 1e-10));
  } catch (const cv::Exception& e) {
    return fail("stereoCalibrate failed: " + e.err);
  }

  // The rectification alignd will build, and what is left of the epipolar
  // error in it: the vertical disparity of every corner.
  cv::Mat R1, R2, P1, P2, Q;
  cv::stereoRectify(K[0], D[0], K[1], D[1], imageSize, R, T, R1, R2, P1, P2, Q,
                    cv::CALIB_ZERO_DISPARITY, 0.0, imageSize);
  double epiSum = 0.0, epiMax = 0.0;
  std::size_t epiCount = 0;
  for (std::size_t v = 0; v < used.size(); ++v) {
    std::vector<cv::Point2f> r0, r1;
    cv::undistortPoints(points[0][v], r0, K[0], D[0], R1, P1);
    cv::undistortPoints(points[1][v], r1, K[1], D[1], R2, P2);
    for (std::size_t i = 0; i < r0.size(); ++i) {
      const double e = std::abs(static_cast<double>(r0[i].y) - r1[i].y);
      epiSum += e;
      epiMax = std::max(epiMax, e);
      ++epiCount;
    }
  }
  const double epiMean = epiSum / static_cast<double>(epiCount);

  alignd::RigCalibration rig;
  rig.imageSize = imageSize;
  rig.source = outPath;
  for (int c = 0; c < 2; ++c) {
    alignd::CameraIntrinsics cam;
    cam.K = cv::Matx33d(K[c].ptr<double>());
    cam.D = D[c].reshape(1, 1).clone();
    rig.cameras.push_back(cam);
  }
  rig.R = {cv::Matx33d::eye(), cv::Matx33d(R.ptr<double>())};
  rig.T = {cv::Vec3d(0, 0, 0), cv::Vec3d(T.ptr<double>())};

  std::printf("views used: %zu of %zu\n", used.size(), files[0].size());
  std::printf("RMS reprojection error: camera 0 %.4f px, camera 1 %.4f px, stereo %.4f px\n",
              rms[0], rms[1], stereoRms);
  std::printf("focal length: camera 0 %.3f / %.3f px, camera 1 %.3f / %.3f px\n",
              rig.cameras[0].K(0, 0), rig.cameras[0].K(1, 1), rig.cameras[1].K(0, 0),
              rig.cameras[1].K(1, 1));
  std::printf("baseline: %.6f (square-size unit), T = [%.6f, %.6f, %.6f]\n", cv::norm(rig.T[1]),
              rig.T[1][0], rig.T[1][1], rig.T[1][2]);
  std::printf("epipolar error after rectification: mean %.4f px, max %.4f px (%zu corners)\n",
              epiMean, epiMax, epiCount);

  if (alignd::Status st = alignd::validateCalibration(rig); !st) {
    return fail("the calibration found is not usable: " + st.message());
  }
  // Preview first, then the calibration: a failed run leaves no calibration.
  {
    const std::size_t v = used.front();
    const cv::Mat a = cv::imread(files[0][v].string(), cv::IMREAD_UNCHANGED);
    const cv::Mat b = cv::imread(files[1][v].string(), cv::IMREAD_UNCHANGED);
    cv::Mat m1x, m1y, m2x, m2y, ra, rb;
    cv::initUndistortRectifyMap(K[0], D[0], R1, P1, imageSize, CV_32FC1, m1x, m1y);
    cv::initUndistortRectifyMap(K[1], D[1], R2, P2, imageSize, CV_32FC1, m2x, m2y);
    cv::remap(a, ra, m1x, m1y, cv::INTER_LINEAR);
    cv::remap(b, rb, m2x, m2y, cv::INTER_LINEAR);
    if (!cv::imwrite(previewPath, preview(ra, rb))) {
      return fail("--preview '" + previewPath + "': cannot write image");
    }
  }
  if (alignd::Status st = alignd::saveCalibration(rig, outPath); !st) return fail(st.message());
  std::printf("wrote %s and %s\n", outPath.c_str(), previewPath.c_str());
  return 0;
}
