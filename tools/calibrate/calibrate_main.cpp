// alignd-calibrate: stereo calibration of a two-camera rig from pairs of
// chessboard images, written as the calibration YAML that alignd loads.
//
//   alignd-calibrate --board 9x6 --square-size 0.02 --camera DIR0 --camera DIR1 --out cal.yml
//
// The images of the two directories are paired in name order. Per view it
// reports whether the board was found in each camera (a view where it was
// not is named and skipped), then the RMS reprojection error of each camera
// and of the stereo fit, and the mean vertical disparity of the corners
// after rectification (the epipolar error alignd's maps would keep). A
// rectified preview of the first used pair with horizontal guide lines is
// written next to the output. Exit 0 on success, 1 on any error (nothing is
// written then), 2 on bad arguments.

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "daemon/align/calibration.h"

namespace fs = std::filesystem;

namespace {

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
  CLI::App app{"Stereo calibration of a two-camera rig from chessboard image pairs"};
  std::string boardText;
  double square = 0.0;
  std::vector<std::string> cameras;
  std::string outPath;
  std::string previewPath;
  int minViews = 8;
  bool fixK3 = true;
  app.add_option("--board", boardText, "inner corners per row x per column, e.g. 9x6")->required();
  app.add_option("--square-size", square, "square side in the unit T is wanted in (e.g. metres)")
      ->required()
      ->check(CLI::PositiveNumber);
  app.add_option("--camera", cameras, "image directory of a camera (reference first), twice")
      ->required()
      ->expected(2);
  app.add_option("--out", outPath, "calibration YAML to write")->required();
  app.add_option("--preview", previewPath, "rectified preview image (default: <out>_preview.png)");
  app.add_option("--min-views", minViews, "fewest usable pairs (board found in both)")
      ->check(CLI::Range(3, 100000));
  app.add_flag("!--free-k3", fixK3, "also estimate the radial k3 term (wide-angle lenses)");
  CLI11_PARSE(app, argc, argv);

  int cols = 0, rows = 0;
  char tail = 0;
  if (std::sscanf(boardText.c_str(), "%dx%d%c", &cols, &rows, &tail) != 2 || cols < 2 || rows < 2) {
    return fail("--board: expected COLSxROWS inner corners (both >= 2), got '" + boardText + "'");
  }
  const cv::Size board(cols, rows);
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

  std::vector<cv::Point3f> boardPoints;
  for (int r = 0; r < rows; ++r) {
    for (int c = 0; c < cols; ++c) {
      boardPoints.emplace_back(static_cast<float>(c * square), static_cast<float>(r * square), 0.f);
    }
  }
  cv::Size imageSize;
  std::vector<std::vector<cv::Point3f>> object;
  std::vector<std::vector<cv::Point2f>> points[2];
  std::vector<std::size_t> used;
  for (std::size_t v = 0; v < files[0].size(); ++v) {
    bool found[2] = {false, false};
    std::vector<cv::Point2f> corners[2];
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
      found[c] = findCorners(toGrey8(img), board, &corners[c]);
    }
    const bool ok = found[0] && found[1];
    std::printf("view %3zu  %s / %s: camera 0 %s, camera 1 %s%s\n", v,
                files[0][v].filename().c_str(), files[1][v].filename().c_str(),
                found[0] ? "found" : "NOT FOUND", found[1] ? "found" : "NOT FOUND",
                ok ? "" : "  (skipped)");
    if (!ok) continue;
    object.push_back(boardPoints);
    points[0].push_back(corners[0]);
    points[1].push_back(corners[1]);
    used.push_back(v);
  }
  if (static_cast<int>(used.size()) < minViews) {
    return fail("board " + boardText + " found in both cameras in " + std::to_string(used.size()) +
                " of " + std::to_string(files[0].size()) + " pairs; at least " +
                std::to_string(minViews) + " are needed (--min-views)");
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
