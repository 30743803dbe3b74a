#include "daemon/align/calibration.h"

#include <array>
#include <cmath>
#include <exception>
#include <filesystem>
#include <optional>
#include <sstream>
#include <system_error>
#include <utility>

#include <opencv2/calib3d.hpp>
#include <opencv2/core/persistence.hpp>

namespace alignd {
namespace {

// R^T·R may differ from I by this much per element. Files written by OpenCV
// carry 16 digits; hand-edited or exported files often only 6-8, which leaves
// errors around 1e-6. A real calibration error never looks like 1e-4.
constexpr double kRotationTolerance = 1e-4;
// |T| below this is "no baseline" in any unit a calibration board uses.
constexpr double kMinBaseline = 1e-9;
// The principal point may lie this fraction of the image size outside it
// (decentred lenses, crops); further out the intrinsics are not this camera's.
constexpr double kPrincipalPointMargin = 0.25;
constexpr int kMaxCameras = 16;

// Where a value came from: the field name as the file spells it and the file.
struct Field {
  std::string name;
  std::string file;
};

std::string fieldError(const Field& field, const std::string& reason) {
  return "calibration '" + field.file + "': field '" + field.name + "': " + reason;
}

std::string shapeOf(const cv::Mat& m) {
  return std::to_string(m.rows) + "x" + std::to_string(m.cols);
}

std::string num(double v) {
  std::ostringstream s;
  s.precision(6);
  s << v;
  return s.str();
}

// The field names that errors about a RigCalibration use, per camera.
struct FieldNames {
  std::vector<Field> K, D, R, T;
  Field imageSize;
};

// The names saveCalibration writes (and validateCalibration reports).
FieldNames canonicalNames(int cameras, const std::string& file) {
  FieldNames n;
  for (int i = 0; i < cameras; ++i) {
    const std::string k = std::to_string(i + 1);
    n.K.push_back({"M" + k, file});
    n.D.push_back({"D" + k, file});
    n.R.push_back({i == 1 ? "R" : "R_1" + k, file});
    n.T.push_back({i == 1 ? "T" : "T_1" + k, file});
  }
  n.imageSize = {"image_width", file};
  return n;
}

Status checkDistortion(const cv::Mat& d, const Field& field) {
  const bool vector = d.rows == 1 || d.cols == 1;
  const int n = static_cast<int>(d.total());
  if (d.empty() || !vector || !(n == 4 || n == 5 || n == 8 || n == 12 || n == 14)) {
    return Status::error(fieldError(
        field, "expected a 1xN or Nx1 matrix with N in {4, 5, 8, 12, 14}, got " + shapeOf(d)));
  }
  if (d.type() != CV_64F) return Status::error(fieldError(field, "expected CV_64F values"));
  if (!cv::checkRange(d)) return Status::error(fieldError(field, "contains NaN or Inf"));
  return Status::ok();
}

bool finite(const cv::Matx33d& m) {
  for (double v : m.val) {
    if (!std::isfinite(v)) return false;
  }
  return true;
}

Status checkIntrinsics(const CameraIntrinsics& cam, cv::Size size, const Field& kField,
                       const Field& dField) {
  const cv::Matx33d& K = cam.K;
  if (!finite(K)) return Status::error(fieldError(kField, "contains NaN or Inf"));
  if (!(K(0, 0) > 0.0) || !(K(1, 1) > 0.0)) {
    return Status::error(fieldError(kField, "non-positive focal length (fx = " + num(K(0, 0)) +
                                                ", fy = " + num(K(1, 1)) + ")"));
  }
  if (K(1, 0) != 0.0 || K(2, 0) != 0.0 || K(2, 1) != 0.0 || std::abs(K(2, 2) - 1.0) > 1e-9) {
    return Status::error(
        fieldError(kField, "not a camera matrix (expected [fx s cx; 0 fy cy; 0 0 1])"));
  }
  const double cx = K(0, 2), cy = K(1, 2);
  const double mx = kPrincipalPointMargin * size.width, my = kPrincipalPointMargin * size.height;
  if (size.width > 0 && size.height > 0 &&
      (cx < -mx || cx > size.width + mx || cy < -my || cy > size.height + my)) {
    return Status::error(fieldError(
        kField, "principal point (" + num(cx) + ", " + num(cy) + ") is far outside the " +
                    std::to_string(size.width) + "x" + std::to_string(size.height) + " image"));
  }
  return checkDistortion(cam.D, dField);
}

Status checkRotation(const cv::Matx33d& R, const Field& field) {
  if (!finite(R)) return Status::error(fieldError(field, "contains NaN or Inf"));
  const cv::Matx33d e = R.t() * R - cv::Matx33d::eye();
  double worst = 0.0;
  for (double v : e.val) worst = std::max(worst, std::abs(v));
  if (worst > kRotationTolerance) {
    return Status::error(
        fieldError(field, "not a rotation (R^T*R differs from I by " + num(worst) + ")"));
  }
  const double det = cv::determinant(R);
  if (std::abs(det - 1.0) > 1e-3) {
    return Status::error(
        fieldError(field, "not a rotation (det = " + num(det) + ", a reflection)"));
  }
  return Status::ok();
}

Status validateRig(const RigCalibration& c, const FieldNames& names, const std::string& source) {
  const int n = c.cameraCount();
  if (n < 2 || n > kMaxCameras) {
    return Status::error("calibration '" + source + "': expected 2.." +
                         std::to_string(kMaxCameras) + " cameras, got " + std::to_string(n));
  }
  if (static_cast<int>(c.R.size()) != n || static_cast<int>(c.T.size()) != n) {
    return Status::error("calibration '" + source + "': R and T must have one entry per camera");
  }
  if (c.imageSize.width <= 0 || c.imageSize.height <= 0) {
    return Status::error(fieldError(names.imageSize, "expected a positive image size, got " +
                                                         std::to_string(c.imageSize.width) + "x" +
                                                         std::to_string(c.imageSize.height)));
  }
  if (cv::norm(c.R[0], cv::Matx33d::eye(), cv::NORM_INF) > 1e-12 || cv::norm(c.T[0]) != 0.0) {
    return Status::error("calibration '" + source +
                         "': camera 1 is the reference: its R must be I and its T zero");
  }
  for (int i = 0; i < n; ++i) {
    if (Status s = checkIntrinsics(c.cameras[i], c.imageSize, names.K[i], names.D[i]); !s) {
      return s;
    }
  }
  for (int i = 1; i < n; ++i) {
    if (Status s = checkRotation(c.R[i], names.R[i]); !s) return s;
    const cv::Vec3d& t = c.T[i];
    if (!std::isfinite(t[0]) || !std::isfinite(t[1]) || !std::isfinite(t[2])) {
      return Status::error(fieldError(names.T[i], "contains NaN or Inf"));
    }
    // Only the reference pair must have a baseline: it defines the rectified
    // frame and the unit of disparity. A further camera may share camera 1's
    // centre (beam splitter); it then simply gets no shift.
    if (i == 1 && cv::norm(t) < kMinBaseline) {
      return Status::error(fieldError(
          names.T[i], "zero baseline (|T| = " + num(cv::norm(t)) + "): the cameras must be apart"));
    }
  }
  return Status::ok();
}

// The open FileStorage documents one calibration is read from (one file, or
// the intrinsics + extrinsics pair of OpenCV's stereo_calib sample).
class CalibrationReader {
 public:
  Status open(const std::string& path) {
    std::error_code ec;
    if (!std::filesystem::exists(path, ec)) {
      return Status::error("calibration '" + path + "': cannot open: no such file");
    }
    if (std::filesystem::is_directory(path, ec)) {
      return Status::error("calibration '" + path + "': cannot open: is a directory");
    }
    Doc doc{path, cv::FileStorage()};
    try {
      if (!doc.fs.open(path, cv::FileStorage::READ)) {
        return Status::error("calibration '" + path + "': cannot open for reading");
      }
    } catch (const cv::Exception& e) {
      return Status::error("calibration '" + path +
                           "': not a valid OpenCV FileStorage YAML/XML file (" + e.err + ")");
    } catch (const std::exception& e) {
      // FileStorage's parser rethrows what it hits (e.g. std::bad_alloc).
      return Status::error("calibration '" + path +
                           "': not a valid OpenCV FileStorage YAML/XML file (" + e.what() + ")");
    }
    docs_.push_back(std::move(doc));
    return Status::ok();
  }
  // A document held in memory (YAML/XML text); `name` is used in messages.
  Status openText(const std::string& text, const std::string& name) {
    Doc doc{name, cv::FileStorage()};
    try {
      if (!doc.fs.open(text, cv::FileStorage::READ | cv::FileStorage::MEMORY)) {
        return Status::error("calibration '" + name +
                             "': not a valid OpenCV FileStorage YAML/XML text");
      }
    } catch (const cv::Exception& e) {
      return Status::error("calibration '" + name +
                           "': not a valid OpenCV FileStorage YAML/XML file (" + e.err + ")");
    } catch (const std::exception& e) {
      return Status::error("calibration '" + name +
                           "': not a valid OpenCV FileStorage YAML/XML file (" + e.what() + ")");
    }
    docs_.push_back(std::move(doc));
    return Status::ok();
  }

  // The first document that has `name`, with the file it is in.
  std::optional<std::pair<cv::FileNode, Field>> find(const std::string& name) const {
    for (const Doc& d : docs_) {
      cv::FileNode node = d.fs[name];
      if (!node.empty() && !node.isNone()) return std::make_pair(node, Field{name, d.path});
    }
    return std::nullopt;
  }
  // The first of several accepted spellings that is present.
  std::optional<std::pair<cv::FileNode, Field>> findAny(
      std::initializer_list<std::string> names) const {
    for (const std::string& n : names) {
      if (auto f = find(n)) return f;
    }
    return std::nullopt;
  }
  const std::string& path(std::size_t i) const { return docs_[std::min(i, docs_.size() - 1)].path; }

 private:
  struct Doc {
    std::string path;
    cv::FileStorage fs;
  };
  std::vector<Doc> docs_;
};

// No matrix of a calibration has more rows or columns (distortion: at most 14).
constexpr int kMaxMatrixDim = 64;

// A matrix in OpenCV's "opencv-matrix" form or as a plain sequence of numbers
// (a 1xN row), converted to CV_64F.
Result<cv::Mat> readMatrix(const cv::FileNode& node, const Field& field) {
  cv::Mat m;
  try {
    if (node.isSeq()) {
      std::vector<double> v;
      for (const cv::FileNode& e : node) {
        if (!e.isInt() && !e.isReal()) {
          return Status::error(
              fieldError(field, "expected a matrix, got a sequence of non-numbers"));
        }
        v.push_back(static_cast<double>(e));
      }
      m = cv::Mat(v, true).reshape(1, 1);
    } else if (node.isMap()) {
      // FileNode >> Mat trusts rows and cols: a non-integer or huge one makes
      // it allocate gigabytes before it looks at the data.
      for (const char* dim : {"rows", "cols"}) {
        const cv::FileNode n = node[dim];
        if (!n.isInt() || static_cast<int>(n) < 1 || static_cast<int>(n) > kMaxMatrixDim) {
          return Status::error(fieldError(field, std::string("'") + dim +
                                                     "' must be an integer in 1.." +
                                                     std::to_string(kMaxMatrixDim)));
        }
      }
      node >> m;
    } else {
      return Status::error(fieldError(field, "expected a matrix, got a scalar or string"));
    }
  } catch (const cv::Exception& e) {
    return Status::error(fieldError(field, "not a readable matrix (" + e.err + ")"));
  }
  if (m.empty()) return Status::error(fieldError(field, "expected a matrix, got an empty one"));
  if (m.channels() != 1) {
    return Status::error(fieldError(field, "expected a single-channel matrix, got " +
                                               std::to_string(m.channels()) + " channels"));
  }
  cv::Mat d;
  m.convertTo(d, CV_64F);
  if (!cv::checkRange(d)) return Status::error(fieldError(field, "contains NaN or Inf"));
  return d;
}

Result<cv::Matx33d> readMatx33(const cv::FileNode& node, const Field& field) {
  Result<cv::Mat> read = readMatrix(node, field);
  if (!read) return read.status();
  cv::Mat m = std::move(read).value();
  if (m.total() == 9 && m.rows == 1) m = m.reshape(1, 3);  // plain 9-number sequence
  if (m.rows != 3 || m.cols != 3) {
    return Status::error(fieldError(field, "expected a 3x3 matrix, got " + shapeOf(m)));
  }
  return cv::Matx33d(m.ptr<double>());
}

// R as a 3x3 matrix or a 3-vector (Rodrigues, as cv::stereoCalibrate's callers often save it).
Result<cv::Matx33d> readRotation(const cv::FileNode& node, const Field& field) {
  Result<cv::Mat> read = readMatrix(node, field);
  if (!read) return read.status();
  cv::Mat m = std::move(read).value();
  if (m.total() == 3 && (m.rows == 1 || m.cols == 1)) {
    cv::Mat r;
    cv::Rodrigues(m.reshape(1, 3), r);
    return cv::Matx33d(r.ptr<double>());
  }
  if (m.total() == 9 && m.rows == 1) m = m.reshape(1, 3);
  if (m.rows != 3 || m.cols != 3) {
    return Status::error(fieldError(
        field, "expected a 3x3 rotation matrix or a 3x1 Rodrigues vector, got " + shapeOf(m)));
  }
  return cv::Matx33d(m.ptr<double>());
}

Result<cv::Vec3d> readTranslation(const cv::FileNode& node, const Field& field) {
  Result<cv::Mat> read = readMatrix(node, field);
  if (!read) return read.status();
  cv::Mat m = std::move(read).value();
  if (m.total() != 3 || (m.rows != 1 && m.cols != 1)) {
    return Status::error(fieldError(field, "expected a 3x1 or 1x3 vector, got " + shapeOf(m)));
  }
  const double* p = m.ptr<double>();
  return cv::Vec3d(p[0], p[1], p[2]);
}

Result<int> readPositiveInt(const cv::FileNode& node, const Field& field) {
  if (!node.isInt() && !node.isReal()) {
    return Status::error(fieldError(field, "expected an integer"));
  }
  const double v = static_cast<double>(node);
  if (!std::isfinite(v) || v != std::floor(v) || v <= 0.0 || v > 1e6) {
    return Status::error(fieldError(field, "expected a positive integer, got " + num(v)));
  }
  return static_cast<int>(v);
}

// image_width + image_height, or imageSize as [w, h] (how FileStorage writes a
// cv::Size) or {width: w, height: h}.
Result<cv::Size> readImageSize(const CalibrationReader& r, Field* where) {
  auto w = r.find("image_width");
  auto h = r.find("image_height");
  if (w || h) {
    if (!w) return Status::error(fieldError({"image_width", h->second.file}, "missing"));
    if (!h) return Status::error(fieldError({"image_height", w->second.file}, "missing"));
    *where = w->second;
    Result<int> width = readPositiveInt(w->first, w->second);
    if (!width) return width.status();
    Result<int> height = readPositiveInt(h->first, h->second);
    if (!height) return height.status();
    return cv::Size(width.value(), height.value());
  }
  auto s = r.findAny({"imageSize", "image_size"});
  if (!s) {
    return Status::error(
        fieldError({"image_width", r.path(0)},
                   "missing: no image_width/image_height and no imageSize (OpenCV's stereo_calib "
                   "sample does not write it: add image_width and image_height)"));
  }
  *where = s->second;
  const cv::FileNode& n = s->first;
  try {
    if (n.isSeq() && n.size() == 2) {
      Result<int> width = readPositiveInt(n[0], s->second);
      if (!width) return width.status();
      Result<int> height = readPositiveInt(n[1], s->second);
      if (!height) return height.status();
      return cv::Size(width.value(), height.value());
    }
    if (n.isMap() && !n["width"].empty() && !n["height"].empty()) {
      Result<int> width = readPositiveInt(n["width"], s->second);
      if (!width) return width.status();
      Result<int> height = readPositiveInt(n["height"], s->second);
      if (!height) return height.status();
      return cv::Size(width.value(), height.value());
    }
  } catch (const cv::Exception& e) {
    return Status::error(fieldError(s->second, "unreadable (" + e.err + ")"));
  }
  return Status::error(fieldError(s->second, "expected [width, height]"));
}

Result<RigCalibration> readRig(const CalibrationReader& r, const std::string& source) {
  RigCalibration c;
  c.source = source;
  FieldNames names;
  const std::string& intrinsicsFile = r.path(0);
  const std::string& extrinsicsFile = r.path(1);

  Result<cv::Size> size = readImageSize(r, &names.imageSize);
  if (!size) return size.status();
  c.imageSize = size.value();

  for (int k = 1; k <= kMaxCameras; ++k) {
    const std::string ks = std::to_string(k);
    auto kNode = r.findAny({"M" + ks, "K" + ks});
    auto dNode = r.find("D" + ks);
    // Camera k's extrinsics relative to camera 1; the pair's are plain R and T.
    std::optional<std::pair<cv::FileNode, Field>> rNode, tNode;
    if (k == 2) {
      rNode = r.findAny({"R", "R_12"});
      tNode = r.findAny({"T", "T_12"});
    } else if (k > 2) {
      rNode = r.find("R_1" + ks);
      tNode = r.find("T_1" + ks);
    }
    if (k > 2 && !kNode && !dNode && !rNode && !tNode) break;  // no further camera

    if (!kNode) return Status::error(fieldError({"M" + ks, intrinsicsFile}, "missing"));
    if (!dNode) return Status::error(fieldError({"D" + ks, intrinsicsFile}, "missing"));
    CameraIntrinsics cam;
    Result<cv::Matx33d> K = readMatx33(kNode->first, kNode->second);
    if (!K) return K.status();
    cam.K = K.value();
    Result<cv::Mat> D = readMatrix(dNode->first, dNode->second);
    if (!D) return D.status();
    if (Status s = checkDistortion(D.value(), dNode->second); !s) return s;
    cam.D = D->reshape(1, 1).clone();
    c.cameras.push_back(cam);
    names.K.push_back(kNode->second);
    names.D.push_back(dNode->second);

    if (k == 1) {
      c.R.push_back(cv::Matx33d::eye());
      c.T.push_back(cv::Vec3d(0, 0, 0));
      names.R.push_back({"R", extrinsicsFile});
      names.T.push_back({"T", extrinsicsFile});
      continue;
    }
    const std::string rName = k == 2 ? "R" : "R_1" + ks;
    const std::string tName = k == 2 ? "T" : "T_1" + ks;
    if (!rNode) return Status::error(fieldError({rName, extrinsicsFile}, "missing"));
    if (!tNode) return Status::error(fieldError({tName, extrinsicsFile}, "missing"));
    Result<cv::Matx33d> R = readRotation(rNode->first, rNode->second);
    if (!R) return R.status();
    Result<cv::Vec3d> T = readTranslation(tNode->first, tNode->second);
    if (!T) return T.status();
    c.R.push_back(R.value());
    c.T.push_back(T.value());
    names.R.push_back(rNode->second);
    names.T.push_back(tNode->second);
  }
  if (Status s = validateRig(c, names, source); !s) return s;
  return c;
}

}  // namespace

Result<RigCalibration> loadCalibration(const std::string& path) {
  CalibrationReader r;
  if (Status s = r.open(path); !s) return s;
  try {
    return readRig(r, path);
  } catch (const cv::Exception& e) {
    // FileNode accessors assert on malformed content we did not foresee.
    return Status::error("calibration '" + path + "': unreadable (" + e.err + ")");
  }
}

Result<RigCalibration> parseCalibration(const std::string& text, const std::string& name) {
  CalibrationReader r;
  if (Status s = r.openText(text, name); !s) return s;
  try {
    return readRig(r, name);
  } catch (const cv::Exception& e) {
    return Status::error("calibration '" + name + "': unreadable (" + e.err + ")");
  }
}

Result<RigCalibration> loadCalibration(const std::string& intrinsicsPath,
                                       const std::string& extrinsicsPath) {
  CalibrationReader r;
  if (Status s = r.open(intrinsicsPath); !s) return s;
  if (Status s = r.open(extrinsicsPath); !s) return s;
  const std::string source = intrinsicsPath + " + " + extrinsicsPath;
  try {
    return readRig(r, source);
  } catch (const cv::Exception& e) {
    return Status::error("calibration '" + source + "': unreadable (" + e.err + ")");
  }
}

Status validateCalibration(const RigCalibration& calibration) {
  const std::string source = calibration.source.empty() ? "<memory>" : calibration.source;
  const int n = calibration.cameraCount();
  if (n > kMaxCameras) return validateRig(calibration, {}, source);  // reports the count
  return validateRig(calibration, canonicalNames(n, source), source);
}

Status saveCalibration(const RigCalibration& calibration, const std::string& path) {
  RigCalibration named = calibration;
  named.source = path;
  if (Status s = validateCalibration(named); !s) return s;
  // Write next to the target and rename, so a reader never sees half a file.
  // The temporary keeps the extension: FileStorage picks YAML/XML/JSON by it.
  const std::filesystem::path target(path);
  const std::filesystem::path tmp = target.parent_path() / (".tmp-" + target.filename().string());
  try {
    cv::FileStorage fs(tmp.string(), cv::FileStorage::WRITE);
    if (!fs.isOpened()) {
      return Status::error("calibration '" + path + "': cannot open '" + tmp.string() +
                           "' for writing");
    }
    fs << "image_width" << calibration.imageSize.width;
    fs << "image_height" << calibration.imageSize.height;
    for (int i = 0; i < calibration.cameraCount(); ++i) {
      const std::string k = std::to_string(i + 1);
      fs << "M" + k << cv::Mat(calibration.cameras[i].K);
      fs << "D" + k << calibration.cameras[i].D;
      if (i == 1) {
        fs << "R" << cv::Mat(calibration.R[1]) << "T" << cv::Mat(calibration.T[1]);
      } else if (i > 1) {
        fs << "R_1" + k << cv::Mat(calibration.R[i]) << "T_1" + k << cv::Mat(calibration.T[i]);
      }
    }
    fs.release();
  } catch (const cv::Exception& e) {
    std::error_code ignored;
    std::filesystem::remove(tmp, ignored);
    return Status::error("calibration '" + path + "': cannot write (" + e.err + ")");
  }
  std::error_code ec;
  std::filesystem::rename(tmp, target, ec);
  if (ec) {
    std::filesystem::remove(tmp, ec);
    return Status::error("calibration '" + path + "': cannot write (" + ec.message() + ")");
  }
  return Status::ok();
}

}  // namespace alignd
