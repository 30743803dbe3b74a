#include "daemon/app/session_replay.h"

#include <algorithm>
#include <fstream>
#include <map>
#include <system_error>

#include <spdlog/spdlog.h>

#include "daemon/align/calibration.h"
#include "daemon/app/provenance.h"
#include "daemon/storage/session_writer.h"
#include "drivers/replay/replay_source.h"

namespace alignd {

namespace fs = std::filesystem;

namespace {

constexpr const char* kAlignmentVersion = "alignd-alignment-1";

Result<DisparitySource> parseDisparitySource(const std::string& text) {
  for (DisparitySource s : {DisparitySource::kFixed, DisparitySource::kAltitude,
                            DisparitySource::kControl, DisparitySource::kTracked}) {
    if (text == toString(s)) return s;
  }
  return Status::error("disparity_source '" + text +
                       "' is not one of fixed, altitude, control, tracked");
}

}  // namespace

nlohmann::json alignmentRecord(const RunRequest& request, const RigAligner& aligner) {
  const StorageOptions& st = request.storage;
  const QualityOptions& q = request.pipeline.alignment.quality;
  nlohmann::json j;
  j["version"] = kAlignmentVersion;
  j["cameras"] = aligner.cameraCount();
  j["remap"] = request.pipeline.alignment.remapper;
  // The output geometry (RectifyOptions): the maps depend on it.
  j["align"] = {{"mode", request.align.mode == AlignMode::kReference ? "reference" : "rectified"},
                {"alpha", request.align.alpha},
                {"reference_passthrough_px", request.align.referencePassthroughMaxPx}};
  j["output_size"] = {aligner.outputSize().width, aligner.outputSize().height};
  j["format"] = toString(st.format);
  j["png_level"] = st.pngLevel;
  j["tiff_compression"] = toString(st.tiffCodec);
  j["tiff_level"] = st.tiffLevel;
  j["raw"] = {{"enabled", st.rawEnabled}, {"format", toString(st.rawFormat)}};
  j["quality"] = {{"enabled", q.enabled},
                  {"downscale", q.downscale},
                  {"data_range", q.dataRange},
                  {"summary_window", q.summaryWindow},
                  {"flag_below", q.flagBelow}};
  // What the TIFF frames' metadata says about each camera (re-aligned files
  // carry the same).
  j["frame_tags"] = nlohmann::json::array();
  for (int c = 0; c < aligner.cameraCount() && c < kMaxCameras; ++c) {
    const FrameTags& t = st.frameTags[static_cast<std::size_t>(c)];
    j["frame_tags"].push_back(
        {{"make", t.make},
         {"model", t.model},
         {"band", t.band},
         {"wavelength_nm", t.wavelengthNm},
         {"rig_name", t.rigName},
         {"rig_camera_index", t.rigCameraIndex},
         {"pixel_pitch_um", request.pixelPitchUm[static_cast<std::size_t>(c)]}});
  }
  return j;
}

Result<RunRequest> sessionReplayRequest(const SessionReplayArgs& args) {
  const fs::path& dir = args.session;
  const std::string where = "session '" + dir.string() + "'";
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) {
    return Status::error(where + ": " +
                         (fs::exists(dir, ec) ? "not a directory" : "does not exist"));
  }

  // The index: raw frames and exact disparities are what make it re-alignable.
  auto index = readIndex(dir / "index.csv");
  if (!index) return Status::error(where + ": " + index.message());
  const std::vector<IndexRow>& rows = index.value();
  if (rows.empty()) return Status::error(where + ": the index names no frame sets");
  if (rows[0].rawFiles.empty()) {
    return Status::error(where +
                         ": recorded without raw frames (index.csv has no raw_cam<i> columns; "
                         "record with storage.raw.enabled or `alignd replay --store-raw`), so "
                         "it cannot be re-aligned");
  }
  if (!rows[0].disparityExact) {
    return Status::error(where + ": index.csv has no disparity_exact column");
  }

  // provenance.json: the calibration copy and the alignment record.
  const fs::path provPath = dir / kProvenanceFile;
  nlohmann::json prov;
  {
    std::ifstream in(provPath);
    if (!in) return Status::error(where + ": '" + provPath.string() + "' cannot be read");
    try {
      prov = nlohmann::json::parse(in);
    } catch (const nlohmann::json::exception& e) {
      return Status::error("'" + provPath.string() + "': not valid JSON: " + e.what());
    }
  }
  // Bit for bit needs the same kernels and encoders: say so when the build differs.
  if (prov.contains("versions") && prov["versions"].is_object()) {
    const BuildVersions now = buildVersions();
    const auto& was = prov["versions"];
    for (const auto& [key, value] :
         {std::pair<const char*, const std::string*>{"alignd", &now.alignd},
          {"git_revision", &now.gitRevision},
          {"opencv", &now.opencv}}) {
      if (was.contains(key) && was[key].is_string() && was[key].get<std::string>() != *value) {
        spdlog::warn("{}: recorded by {} {}, re-aligned by {}: the aligned files may differ", where,
                     key, was[key].get<std::string>(), *value);
      }
    }
  }
  RunRequest request;
  nlohmann::json align;
  try {
    if (!prov.contains("alignment") || !prov["alignment"].is_object()) {
      return Status::error("'" + provPath.string() +
                           "': no \"alignment\" record (written by a version that did not record "
                           "the alignment options)");
    }
    align = prov["alignment"];
    if (align.value("version", "") != kAlignmentVersion) {
      return Status::error("'" + provPath.string() + "': alignment record version '" +
                           align.value("version", "") + "' is not '" + kAlignmentVersion + "'");
    }
    const auto& cal = prov.at("calibration");
    if (!cal.is_array() || cal.empty()) {
      return Status::error("'" + provPath.string() + "': no calibration copy recorded");
    }
    request.calibration = (dir / cal.at(0).at("copy").get<std::string>()).string();
    if (cal.size() > 1) {
      request.calibrationExtrinsics = (dir / cal.at(1).at("copy").get<std::string>()).string();
    }
    auto format = parseImageFormat(align.at("format").get<std::string>());
    auto codec = parseTiffCodec(align.at("tiff_compression").get<std::string>());
    if (!format) return Status::error("'" + provPath.string() + "': " + format.message());
    if (!codec) return Status::error("'" + provPath.string() + "': " + codec.message());
    request.storage.format = format.value();
    request.storage.tiffCodec = codec.value();
    request.storage.pngLevel = align.at("png_level").get<int>();
    request.storage.tiffLevel = align.at("tiff_level").get<int>();
    if (align.contains("frame_tags")) {  // sessions recorded before it have none
      const auto& tags = align.at("frame_tags");
      for (std::size_t c = 0; c < tags.size() && c < request.storage.frameTags.size(); ++c) {
        FrameTags& t = request.storage.frameTags[c];
        const auto& r = tags.at(c);
        t.make = r.at("make").get<std::string>();
        t.model = r.at("model").get<std::string>();
        t.band = r.at("band").get<std::string>();
        t.wavelengthNm = r.at("wavelength_nm").get<double>();
        t.rigName = r.at("rig_name").get<std::string>();
        t.rigCameraIndex = r.at("rig_camera_index").get<int>();
        request.pixelPitchUm[c] = r.at("pixel_pitch_um").get<double>();
      }
    }
    request.pipeline.alignment.remapper = align.at("remap").get<std::string>();
    const auto& geometry = align.at("align");
    const std::string mode = geometry.at("mode").get<std::string>();
    if (mode != "rectified" && mode != "reference") {
      return Status::error("'" + provPath.string() + "': align mode '" + mode +
                           "' is not rectified or reference");
    }
    request.align.mode = mode == "reference" ? AlignMode::kReference : AlignMode::kRectified;
    request.align.alpha = geometry.at("alpha").get<double>();
    request.align.referencePassthroughMaxPx = geometry.at("reference_passthrough_px").get<double>();
    const auto& q = align.at("quality");
    request.pipeline.alignment.quality.enabled = q.at("enabled").get<bool>();
    request.pipeline.alignment.quality.downscale = q.at("downscale").get<int>();
    request.pipeline.alignment.quality.dataRange = q.at("data_range").get<double>();
    request.pipeline.alignment.quality.summaryWindow = q.at("summary_window").get<int>();
    request.pipeline.alignment.quality.flagBelow = q.at("flag_below").get<double>();
    const auto& size = align.at("output_size");
    const cv::Size recordedSize(size.at(0).get<int>(), size.at(1).get<int>());
    // The calibration copy must give the recorded geometry.
    auto calibration = request.calibrationExtrinsics.empty()
                           ? loadCalibration(request.calibration)
                           : loadCalibration(request.calibration, request.calibrationExtrinsics);
    if (!calibration) return Status::error(where + ": " + calibration.message());
    auto aligner = RigAligner::create(calibration.value(), request.align);
    if (!aligner) return Status::error(where + ": calibration copy: " + aligner.message());
    if (aligner->outputSize() != recordedSize) {
      return Status::error(
          where + ": the calibration copy gives " + std::to_string(aligner->outputSize().width) +
          "x" + std::to_string(aligner->outputSize().height) +
          " aligned images, the session recorded " + std::to_string(recordedSize.width) + "x" +
          std::to_string(recordedSize.height));
    }
  } catch (const nlohmann::json::exception& e) {
    return Status::error("'" + provPath.string() + "': alignment record: " + e.what());
  }

  // Every raw file the index names, per camera in index order, with its timestamp.
  const std::size_t cameras = rows[0].rawFiles.size();
  std::vector<std::vector<std::string>> files(cameras);
  std::vector<std::vector<std::int64_t>> stamps(cameras);
  std::int64_t spread = 0;
  std::size_t missing = 0;
  std::string firstMissing;
  for (const IndexRow& row : rows) {
    if (!row.disparityExact) {
      return Status::error(where + ": index row of set " + std::to_string(row.seq) +
                           " has no disparity_exact");
    }
    auto source = parseDisparitySource(row.disparitySource);
    if (!source) {
      return Status::error(where + ": index row of set " + std::to_string(row.seq) + ": " +
                           source.message());
    }
    // The maps' disparity and the offset on top as recorded; a session from
    // before offsets has the whole disparity in its maps.
    if (row.disparityBaseExact.has_value() != row.disparityOffsetExact.has_value()) {
      return Status::error(where + ": index row of set " + std::to_string(row.seq) +
                           " has only one of disparity_base_exact and disparity_offset_exact");
    }
    if (row.disparityBaseExact) {
      request.pipeline.realignment.recordedSets.push_back(
          {row.seq, *row.disparityBaseExact, source.value(), *row.disparityOffsetExact});
    } else {
      request.pipeline.realignment.recordedSets.push_back(
          {row.seq, *row.disparityExact, source.value(), 0.0});
    }
    for (std::size_t c = 0; c < cameras; ++c) {
      const fs::path f = dir / row.rawFiles[c];
      if (!fs::is_regular_file(f, ec)) {
        if (missing++ == 0) firstMissing = f.string();
      }
      files[c].push_back(f.string());
      if (!stamps[c].empty() && row.timestampsNs[c] < stamps[c].back()) {
        return Status::error(where + ": index row of set " + std::to_string(row.seq) + ": t_cam" +
                             std::to_string(c) + "_ns goes back in time");
      }
      stamps[c].push_back(row.timestampsNs[c]);
    }
    const auto [lo, hi] = std::minmax_element(row.timestampsNs.begin(), row.timestampsNs.end());
    spread = std::max(spread, *hi - *lo);
  }
  if (missing > 0) {
    return Status::error(where + ": raw frame '" + firstMissing + "' is missing" +
                         (missing > 1 ? " (and " + std::to_string(missing - 1) + " more)" : "") +
                         "; the session cannot be re-aligned as recorded");
  }

  for (std::size_t c = 0; c < cameras; ++c) {
    ReplayOptions o;
    o.camera = static_cast<int>(c);
    o.path = (dir / "raw" / ("cam" + std::to_string(c))).string();
    o.files = std::move(files[c]);
    o.timestamps = std::move(stamps[c]);
    o.fast = true;
    request.sources.push_back(std::make_unique<ReplaySource>(std::move(o)));
  }
  // The recorded sets pair again exactly: no tolerance wider than they need.
  request.pipeline.plumbing.pairingToleranceNs = std::max<std::int64_t>(spread, 1);
  request.pipeline.plumbing.overflow = OverflowPolicy::kBlock;
  request.pipeline.alignment.trackDisparity = false;
  request.disparity.mode = DisparityConfig::Mode::kFixed;
  request.disparity.px = request.pipeline.realignment.recordedSets.front().disparityPx;
  request.storage.root = args.out;
  request.storage.rawEnabled = args.storeRaw;
  request.storage.rawFormat = request.storage.format;
  request.storage.minFreeBytes = args.minFreeBytes;
  request.storage.fsync = args.fsync;
  request.socketPath = args.socketPath;
  return request;
}

}  // namespace alignd
