#include "tools/eval/session_eval.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <map>
#include <memory>
#include <optional>
#include <sstream>
#include <system_error>

#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include "daemon/align/calibration.h"
#include "daemon/align/rig_aligner.h"
#include "daemon/storage/session_writer.h"
#include "tools/eval/ssim.h"
#include "tools/simulate/ground_truth.h"

namespace alignd::eval {

namespace fs = std::filesystem;

namespace {

// How far (mean absolute difference over the valid overlap, as a fraction of
// full scale: 0.5 DN of 8 bits) a session's frame may be from its raw frame
// remapped here through its camera's maps: alignd's kernels (fast and
// cv::remap, either mode) measured 0.000003 DN from them on the end-to-end
// flight; maps 0.5 px off differ by 1.6-1.9 DN, a different frame or
// calibration by tens.
constexpr double kMaxImageDifference = 0.002;

Result<fs::path> findSessionDir(const fs::path& dir) {
  std::error_code ec;
  if (!fs::exists(dir, ec)) return Status::error("session '" + dir.string() + "': does not exist");
  if (fs::exists(dir / "index.csv", ec)) return dir;
  if (!fs::is_directory(dir, ec)) {
    return Status::error("session '" + dir.string() + "': not a directory");
  }
  std::vector<fs::path> found;
  for (fs::directory_iterator it(dir, ec), end; !ec && it != end; it.increment(ec)) {
    if (it->is_directory(ec) && fs::exists(it->path() / "index.csv", ec)) {
      found.push_back(it->path());
    }
  }
  if (found.empty()) {
    return Status::error("session '" + dir.string() +
                         "': no index.csv in it nor in a session directory under it");
  }
  if (found.size() > 1) {
    return Status::error("session '" + dir.string() + "': holds " + std::to_string(found.size()) +
                         " sessions; pass one of them");
  }
  return found.front();
}

bool isImageName(const fs::path& p) {
  std::string ext = p.extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  const std::string name = p.filename().string();
  return !name.empty() && name[0] != '.' &&
         (ext == ".png" || ext == ".tif" || ext == ".tiff" || ext == ".pgm" || ext == ".ppm" ||
          ext == ".pnm");
}

// The raw frames of one camera in the order alignd's replay reads them (byte-wise name order).
Result<std::vector<fs::path>> listFrames(const fs::path& dir) {
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) {
    return Status::error("truth '" + dir.string() + "': no such directory of raw frames");
  }
  std::vector<fs::path> files;
  for (fs::directory_iterator it(dir, ec), end; !ec && it != end; it.increment(ec)) {
    if (it->is_regular_file(ec) && isImageName(it->path())) files.push_back(it->path());
  }
  if (ec) return Status::error("truth '" + dir.string() + "': cannot list: " + ec.message());
  std::sort(files.begin(), files.end(), [](const fs::path& a, const fs::path& b) {
    return a.filename().string() < b.filename().string();
  });
  return files;
}

Result<cv::Mat> readMono(const fs::path& path, cv::Size expected, const std::string& what) {
  std::error_code ec;
  if (!fs::exists(path, ec)) return Status::error(what + " '" + path.string() + "': missing");
  cv::Mat m = cv::imread(path.string(), cv::IMREAD_UNCHANGED);
  if (m.empty()) {
    return Status::error(what + " '" + path.string() + "': not a readable image");
  }
  if (m.channels() != 1 || (m.depth() != CV_8U && m.depth() != CV_16U)) {
    return Status::error(what + " '" + path.string() + "': expected 8- or 16-bit mono, got " +
                         std::to_string(m.channels()) + " channel(s) of depth " +
                         std::to_string(m.depth()));
  }
  if (m.size() != expected) {
    return Status::error(what + " '" + path.string() + "': " + std::to_string(m.cols) + "x" +
                         std::to_string(m.rows) + ", the calibration says " +
                         std::to_string(expected.width) + "x" + std::to_string(expected.height));
  }
  return m;
}

double meanOf(const std::vector<double>& v) {
  if (v.empty()) return std::nan("");
  double s = 0.0;
  for (double x : v) s += x;
  return s / static_cast<double>(v.size());
}

std::string fixed(double v, int digits) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*f", digits, v);
  return buf;
}

}  // namespace

Result<SessionEvaluation> evaluateSession(const EvalOptions& options) {
  Result<fs::path> sessionDir = findSessionDir(options.session);
  if (!sessionDir) return sessionDir.status();
  SessionEvaluation out;
  out.sessionDir = sessionDir.value();

  const fs::path indexPath = out.sessionDir / "index.csv";
  Result<std::vector<IndexRow>> index = readIndex(indexPath);
  if (!index) return index.status();
  if (index->empty()) return Status::error("index '" + indexPath.string() + "': no rows");

  std::error_code ec;
  if (!fs::is_directory(options.truth, ec)) {
    return Status::error("truth '" + options.truth.string() + "': not a directory");
  }
  Result<RigCalibration> truthCal = loadCalibration((options.truth / "calibration.yml").string());
  if (!truthCal) return truthCal.status();
  Result<RigCalibration> usedCal =
      options.calibration.empty() ? truthCal : loadCalibration(options.calibration.string());
  if (!usedCal) return usedCal.status();
  const int cameras = static_cast<int>(index->front().files.size());
  out.cameras = cameras;
  if (cameras != truthCal->cameraCount() || cameras != usedCal->cameraCount()) {
    return Status::error("index '" + indexPath.string() + "': " + std::to_string(cameras) +
                         " cameras, the calibration has " + std::to_string(usedCal->cameraCount()) +
                         " and the truth " + std::to_string(truthCal->cameraCount()));
  }
  if (truthCal->imageSize != usedCal->imageSize) {
    return Status::error("calibration '" + usedCal->source +
                         "': image size differs from the truth's");
  }
  Result<RigAligner> aligner = RigAligner::create(
      usedCal.value(),
      RectifyOptions{options.alpha, options.alignMode, options.referencePassthroughPx});
  if (!aligner) return aligner.status();

  const fs::path truthCsv = options.truth / "ground_truth.csv";
  Result<std::vector<sim::GroundTruthRow>> truth = sim::readGroundTruth(truthCsv.string());
  if (!truth) return truth.status();
  std::map<std::int64_t, std::size_t> byTime;
  for (std::size_t k = 0; k < truth->size(); ++k) byTime[truth.value()[k].timestampNs] = k;
  // A quarter of the smallest frame interval (the pairing tolerance's
  // default): the most a recorded timestamp may move and still name one frame.
  std::int64_t tolerance = 0;
  if (byTime.size() >= 2) {
    std::int64_t smallest = INT64_MAX;
    for (auto it = std::next(byTime.begin()); it != byTime.end(); ++it) {
      smallest = std::min(smallest, it->first - std::prev(it)->first);
    }
    tolerance = smallest / 4;
  }

  std::vector<std::vector<fs::path>> raw(static_cast<std::size_t>(cameras));
  for (int c = 0; c < cameras; ++c) {
    const fs::path dir = options.truth / ("cam" + std::to_string(c));
    Result<std::vector<fs::path>> files = listFrames(dir);
    if (!files) return files.status();
    if (files->size() < truth->size()) {
      return Status::error("truth '" + dir.string() + "': " + std::to_string(files->size()) +
                           " frames, ground_truth.csv has " + std::to_string(truth->size()));
    }
    raw[static_cast<std::size_t>(c)] = std::move(files).value();
  }

  const cv::Size size = aligner->outputSize();
  std::unique_ptr<MapSet> maps;
  std::vector<float> pooled;
  std::vector<double> ssimBefore, ssimAfter, alignMs;
  for (const IndexRow& row : index.value()) {
    const std::string at = "index '" + indexPath.string() + "' seq " + std::to_string(row.seq);
    if (static_cast<int>(row.files.size()) != cameras ||
        static_cast<int>(row.timestampsNs.size()) != cameras) {
      return Status::error(at + ": camera count differs from the first row");
    }
    auto it = byTime.lower_bound(row.timestampsNs[0] - tolerance);
    if (it == byTime.end() || std::llabs(it->first - row.timestampsNs[0]) > tolerance) {
      return Status::error(at + ": t_cam0_ns " + std::to_string(row.timestampsNs[0]) +
                           " matches no frame of '" + truthCsv.string() +
                           "' (was this session replayed from this flight?)");
    }
    const std::size_t pos = it->second;
    const sim::GroundTruthRow& gt = truth.value()[pos];
    if (!std::isfinite(row.disparityPx)) return Status::error(at + ": disparity_px is not finite");
    if (!maps || maps->disparityPx != row.disparityPx) {
      maps = aligner->buildMaps(row.disparityPx);
      if (!maps)
        return Status::error(at + ": cannot build maps for disparity_px " +
                             std::to_string(row.disparityPx));
    }
    if (maps->validOverlap.width < 16 || maps->validOverlap.height < 16) {
      return Status::error(at + ": the valid overlap at disparity_px " +
                           std::to_string(row.disparityPx) + " is empty");
    }
    std::vector<cv::Mat> aligned, rawFrames;
    for (int c = 0; c < cameras; ++c) {
      const auto ci = static_cast<std::size_t>(c);
      Result<cv::Mat> a = readMono(out.sessionDir / row.files[ci], size, "aligned frame");
      if (!a) return a.status();
      aligned.push_back(std::move(a).value());
      Result<cv::Mat> r = readMono(raw[ci][pos], truthCal->imageSize, "raw frame");
      if (!r) return r.status();
      rawFrames.push_back(std::move(r).value());
    }

    // Every camera's aligned frame must be its raw frame through its own
    // maps: otherwise the session came from another flight, calibration or
    // alpha (or a camera's frame was written with another camera's or
    // another disparity's maps), and every number below would be
    // meaningless. The end-point error is a property of those maps.
    std::vector<double> differences;
    for (int c = 0; c < cameras; ++c) {
      const auto ci = static_cast<std::size_t>(c);
      const fs::path file = out.sessionDir / row.files[ci];
      cv::Mat expected(size, rawFrames[ci].type());
      if (!maps->maps[ci].apply(rawFrames[ci], expected)) {
        return Status::error(at + ": cannot remap raw frame '" + raw[ci][pos].string() + "'");
      }
      if (expected.type() != aligned[ci].type()) {
        return Status::error(at + ": aligned frame '" + file.string() +
                             "' has another bit depth than raw frame '" + raw[ci][pos].string() +
                             "'");
      }
      const double fullScale = expected.depth() == CV_8U ? 255.0 : 65535.0;
      const double diff =
          cv::mean(cv::abs(expected(maps->validOverlap) - aligned[ci](maps->validOverlap)))[0];
      if (diff > kMaxImageDifference * fullScale) {
        return Status::error(at + ": aligned frame '" + file.string() + "' is not raw frame '" +
                             raw[ci][pos].string() + "' through camera " + std::to_string(c) +
                             "'s maps at disparity_px " + fixed(row.disparityPx, 4) +
                             " (mean difference " + fixed(diff, 2) +
                             " DN): was the session made from this flight and calibration?");
      }
      differences.push_back(diff);
    }

    FrameEvaluation fe;
    fe.referenceDifferenceDn = differences[0];
    fe.imageDifferenceDn.assign(differences.begin() + 1, differences.end());
    fe.seq = row.seq;
    fe.truthFrame = gt.frame;
    fe.disparityPx = row.disparityPx;
    fe.trueDisparityPx = gt.trueDisparityPx;
    fe.validOverlap = maps->validOverlap;
    for (int c = 1; c < cameras; ++c) {
      fe.epe.push_back(groundEndPointError(truthCal.value(), aligner.value(), *maps, c, gt.plane,
                                           maps->validOverlap, options.step, &pooled));
      const double before =
          ssim(rawFrames[0], rawFrames[static_cast<std::size_t>(c)], maps->validOverlap);
      const double after =
          ssim(aligned[0], aligned[static_cast<std::size_t>(c)], maps->validOverlap);
      fe.ssimBefore.push_back(before);
      fe.ssimAfter.push_back(after);
      ssimBefore.push_back(before);
      ssimAfter.push_back(after);
    }
    alignMs.push_back(row.alignMs);
    out.frames.push_back(std::move(fe));
  }
  out.epe = summarise(std::move(pooled));
  out.ssimBeforeMean = meanOf(ssimBefore);
  out.ssimAfterMean = meanOf(ssimAfter);
  out.ssimAfterMin = *std::min_element(ssimAfter.begin(), ssimAfter.end());
  out.meanAlignMs = meanOf(alignMs);
  return out;
}

std::string formatSummary(const SessionEvaluation& e) {
  double dispErr = 0.0, dispErrMax = 0.0;
  for (const FrameEvaluation& f : e.frames) {
    const double d = std::abs(f.disparityPx - f.trueDisparityPx);
    dispErr += d;
    dispErrMax = std::max(dispErrMax, d);
  }
  dispErr /= static_cast<double>(std::max<std::size_t>(e.frames.size(), 1));
  std::ostringstream s;
  s << "session " << e.sessionDir.string() << ": " << e.frames.size() << " sets aligned ("
    << e.cameras << " cameras), mean align time " << fixed(e.meanAlignMs, 2) << " ms per set\n";
  s << "alignment error vs ground truth: mean " << fixed(e.epe.mean, 3) << " px, p95 "
    << fixed(e.epe.p95, 3) << " px, max " << fixed(e.epe.max, 3) << " px (" << e.epe.samples
    << " samples over the valid overlap)\n";
  s << "SSIM over the valid overlap: before alignment " << fixed(e.ssimBeforeMean, 3) << ", after "
    << fixed(e.ssimAfterMean, 3) << " (min " << fixed(e.ssimAfterMin, 3) << ")\n";
  s << "disparity used vs true: mean |error| " << fixed(dispErr, 3) << " px, max "
    << fixed(dispErrMax, 3) << " px\n";
  return s.str();
}

std::string formatJson(const SessionEvaluation& e) {
  auto number = [](double v) -> nlohmann::json {
    if (!std::isfinite(v)) return nullptr;
    return v;
  };
  auto stats = [&](const EpeStats& s) {
    return nlohmann::json{{"mean_px", number(s.mean)},
                          {"p95_px", number(s.p95)},
                          {"max_px", number(s.max)},
                          {"samples", s.samples}};
  };
  nlohmann::json j;
  j["session"] = e.sessionDir.string();
  j["cameras"] = e.cameras;
  j["sets"] = e.frames.size();
  j["mean_align_ms"] = number(e.meanAlignMs);
  j["epe"] = stats(e.epe);
  j["ssim_before_mean"] = number(e.ssimBeforeMean);
  j["ssim_after_mean"] = number(e.ssimAfterMean);
  j["ssim_after_min"] = number(e.ssimAfterMin);
  nlohmann::json frames = nlohmann::json::array();
  for (const FrameEvaluation& f : e.frames) {
    nlohmann::json fj;
    fj["seq"] = f.seq;
    fj["truth_frame"] = f.truthFrame;
    fj["disparity_px"] = number(f.disparityPx);
    fj["true_disparity_px"] = number(f.trueDisparityPx);
    fj["reference_difference_dn"] = number(f.referenceDifferenceDn);
    fj["valid_overlap"] = {f.validOverlap.x, f.validOverlap.y, f.validOverlap.width,
                           f.validOverlap.height};
    nlohmann::json cams = nlohmann::json::array();
    for (std::size_t i = 0; i < f.epe.size(); ++i) {
      cams.push_back({{"camera", i + 1},
                      {"epe", stats(f.epe[i])},
                      {"image_difference_dn", number(f.imageDifferenceDn[i])},
                      {"ssim_before", number(f.ssimBefore[i])},
                      {"ssim_after", number(f.ssimAfter[i])}});
    }
    fj["cameras"] = std::move(cams);
    frames.push_back(std::move(fj));
  }
  j["frames"] = std::move(frames);
  return j.dump(2) + "\n";
}

}  // namespace alignd::eval
