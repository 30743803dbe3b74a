#include "tools/simulate/ground_truth.h"

#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <map>
#include <sstream>

namespace alignd::sim {

namespace {

constexpr const char* kHeader =
    "frame,timestamp_ns,altitude_m,true_disparity_px,nx,ny,nz,d_m,x_m,y_m,roll_deg,pitch_deg,"
    "yaw_deg";

std::vector<std::string> splitCsv(const std::string& line) {
  std::vector<std::string> fields;
  std::stringstream ss(line);
  std::string field;
  while (std::getline(ss, field, ',')) {
    while (!field.empty() && (field.back() == '\r' || field.back() == ' ')) field.pop_back();
    fields.push_back(field);
  }
  return fields;
}

}  // namespace

GroundPlane groundPlaneInCam0(const RigPose& pose) {
  // World plane z = 0: for X_w = Rw·X + C, (0,0,1)·X_w = 0 <=> (-Rw^T e_z)·X = C_z.
  const cv::Vec3d down = pose.worldFromCam0.t() * cv::Vec3d(0.0, 0.0, -1.0);
  GroundPlane plane;
  plane.normal = down / cv::norm(down);
  plane.distance = pose.cam0Position[2];
  return plane;
}

double trueDisparity(const RigAligner& aligner, const GroundPlane& plane, int camera) {
  const cv::Size size = aligner.outputSize();
  const cv::Vec3d centre((size.width - 1) * 0.5, (size.height - 1) * 0.5, 1.0);
  const cv::Matx33d& k0 = aligner.newCamera(0);
  const cv::Vec3d rayRect = k0.inv() * centre;
  const cv::Vec3d ray = aligner.rectRotation(0).t() * rayRect;
  const cv::Vec3d x0 = ray * (plane.distance / plane.normal.dot(ray));
  const RigCalibration& cal = aligner.calibration();
  const auto ci = static_cast<std::size_t>(camera);
  const cv::Vec3d xi = aligner.rectRotation(camera) * (cal.R[ci] * x0 + cal.T[ci]);
  const cv::Vec3d pi = aligner.newCamera(camera) * (xi / xi[2]);
  const cv::Vec2d shift = aligner.shiftPerPixel(camera);
  const cv::Vec2d delta(centre[0] - pi[0], centre[1] - pi[1]);
  return delta.dot(shift) / shift.dot(shift);
}

Status writeGroundTruth(const std::string& path, const std::vector<GroundTruthRow>& rows) {
  std::FILE* f = std::fopen(path.c_str(), "w");
  if (f == nullptr) return Status::error(path + ": cannot open for writing");
  std::fprintf(f, "%s\n", kHeader);
  for (const GroundTruthRow& r : rows) {
    std::fprintf(f, "%d,%lld,%.6f,%.6f,%.9f,%.9f,%.9f,%.6f,%.6f,%.6f,%.6f,%.6f,%.6f\n", r.frame,
                 static_cast<long long>(r.timestampNs), r.altitudeM, r.trueDisparityPx,
                 r.plane.normal[0], r.plane.normal[1], r.plane.normal[2], r.plane.distance, r.xM,
                 r.yM, r.rollDeg, r.pitchDeg, r.yawDeg);
  }
  if (std::fclose(f) != 0) return Status::error(path + ": write failed");
  return Status::ok();
}

Result<std::vector<GroundTruthRow>> readGroundTruth(const std::string& path) {
  std::ifstream in(path);
  if (!in) return Status::error(path + ": cannot open");
  std::string line;
  if (!std::getline(in, line)) return Status::error(path + ": empty file (no header)");
  const std::vector<std::string> header = splitCsv(line);
  std::map<std::string, std::size_t> column;
  for (std::size_t i = 0; i < header.size(); ++i) column[header[i]] = i;
  for (const char* required :
       {"frame", "timestamp_ns", "altitude_m", "true_disparity_px", "nx", "ny", "nz", "d_m"}) {
    if (column.count(required) == 0) {
      return Status::error(path + ": header has no column '" + required + "'");
    }
  }
  std::vector<GroundTruthRow> rows;
  int lineNo = 1;
  while (std::getline(in, line)) {
    ++lineNo;
    if (line.empty() || line == "\r") continue;
    const std::vector<std::string> f = splitCsv(line);
    if (f.size() < header.size()) {
      return Status::error(path + ": line " + std::to_string(lineNo) + ": " +
                           std::to_string(f.size()) + " fields, header has " +
                           std::to_string(header.size()));
    }
    auto number = [&](const char* name, double* out) {
      auto it = column.find(name);
      if (it == column.end()) return true;  // optional column
      const std::string& text = f[it->second];
      char* end = nullptr;
      errno = 0;
      *out = std::strtod(text.c_str(), &end);
      return errno == 0 && end != text.c_str() && *end == '\0';
    };
    GroundTruthRow r;
    double frame = 0.0;
    bool ok = number("frame", &frame) && number("altitude_m", &r.altitudeM) &&
              number("true_disparity_px", &r.trueDisparityPx) && number("nx", &r.plane.normal[0]) &&
              number("ny", &r.plane.normal[1]) && number("nz", &r.plane.normal[2]) &&
              number("d_m", &r.plane.distance) && number("x_m", &r.xM) && number("y_m", &r.yM) &&
              number("roll_deg", &r.rollDeg) && number("pitch_deg", &r.pitchDeg) &&
              number("yaw_deg", &r.yawDeg);
    const std::string& ts = f[column["timestamp_ns"]];
    char* end = nullptr;
    errno = 0;
    r.timestampNs = std::strtoll(ts.c_str(), &end, 10);
    ok = ok && errno == 0 && end != ts.c_str() && *end == '\0';
    if (!ok) {
      return Status::error(path + ": line " + std::to_string(lineNo) + ": not a number");
    }
    r.frame = static_cast<int>(frame);
    const double n = cv::norm(r.plane.normal);
    if (!(n > 0.5 && n < 1.5)) {
      return Status::error(path + ": line " + std::to_string(lineNo) +
                           ": field 'nx,ny,nz': not a unit normal");
    }
    r.plane.normal /= n;
    rows.push_back(r);
  }
  if (rows.empty()) return Status::error(path + ": no rows");
  return rows;
}

}  // namespace alignd::sim
