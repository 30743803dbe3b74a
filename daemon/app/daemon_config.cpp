#include "daemon/app/daemon_config.h"

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "daemon/core/yaml_reader.h"

namespace alignd {

namespace {

std::string resolve(const std::string& path, const std::string& base) {
  if (path.empty() || base.empty() || std::filesystem::path(path).is_absolute()) return path;
  return (std::filesystem::path(base) / path).lexically_normal().string();
}

}  // namespace

Result<DaemonConfig> parseDaemonConfig(const std::string& yamlText, const std::string& file,
                                       const std::string& configDir) {
  YAML::Node root;
  try {
    root = YAML::Load(yamlText);
  } catch (const YAML::Exception& e) {
    return Status::error("config '" + file + "': not valid YAML: " + e.what());
  }
  if (!root.IsMap())
    return Status::error("config '" + file + "': expected a mapping at the top level");

  DaemonConfig c;
  c.file = file;
  c.configDir = configDir;
  YamlSection top(root);

  // calibration: FILE, or {intrinsics: FILE, extrinsics: FILE}
  if (top.has("calibration") && top.node()["calibration"].IsMap()) {
    YamlSection cal = top.section("calibration");
    c.calibration = resolve(cal.requiredString("intrinsics"), configDir);
    c.calibrationExtrinsics = resolve(cal.requiredString("extrinsics"), configDir);
    cal.finish();
  } else {
    c.calibration = resolve(top.requiredString("calibration"), configDir);
  }

  auto cams = top.list("cameras");
  if (cams.size() < 2 && top.has("cameras")) top.error("cameras", "at least 2 cameras are needed");
  if (!top.has("cameras")) top.error("cameras", "missing (required): a list of at least 2 cameras");
  if (cams.size() > static_cast<std::size_t>(kMaxCameras)) {
    top.error("cameras", "at most " + std::to_string(kMaxCameras) + " cameras");
  }
  for (auto& cam : cams) {
    CameraConfig cc;
    cc.path = cam.path();
    cc.source = cam.choice("source", "", {"replay", "aravis", "v4l2"});
    if (!cam.has("source")) cam.error("source", "missing (required): replay, aravis or v4l2");
    if (!cc.source.empty()) {
      if (cam.has(cc.source) && !cam.node()[cc.source].IsMap()) {
        cam.error(cc.source, "expected a mapping");
      }
      cc.section = cam.node()[cc.source] ? cam.node()[cc.source] : YAML::Node(YAML::NodeType::Map);
      (void)cam.section(cc.source);  // marks the key known; the driver checks its fields
    }
    (void)cam.optionalString("name");
    // What the TIFF frames' metadata says about this camera (EXIF, XMP).
    FrameTags& tags =
        c.storage.frameTags[std::min(c.cameras.size(), c.storage.frameTags.size() - 1)];
    for (auto [key, value] : {std::pair<const char*, std::string*>{"make", &tags.make},
                              {"model", &tags.model},
                              {"band", &tags.band}}) {
      *value = cam.string(key, "");
      if (const std::string why = checkTagText(*value); !why.empty()) cam.error(key, why);
    }
    tags.wavelengthNm = cam.number("wavelength_nm", 0.0, 100.0, 100000.0);
    cc.pixelPitchUm = cam.number("pixel_pitch_um", 0.0, 0.1, 1000.0);
    tags.rigCameraIndex = static_cast<int>(c.cameras.size());
    cam.finish();
    c.cameras.push_back(cc);
  }

  // rig: the rig's name in the frames' XMP (Camera:RigName).
  YamlSection rig = top.section("rig");
  const std::string rigName = rig.string("name", "");
  if (const std::string why = checkTagText(rigName); !why.empty()) rig.error("name", why);
  rig.finish();
  for (FrameTags& t : c.storage.frameTags) t.rigName = rigName;

  // trigger: the GPIO trigger's fields, checked by makeGpioTrigger() (main.cpp).
  if (top.has("trigger")) {
    (void)top.section("trigger");  // marks the key known; an error when not a mapping
    const YAML::Node t = top.node()["trigger"];
    if (t.IsMap()) c.trigger = t;
  }

  YamlSection d = top.section("disparity");
  const std::string mode = d.choice("mode", "fixed", {"fixed", "altitude", "auto"});
  if (mode == "auto") {
    // The tracker's start value: px, or altitude_m, or 0.
    c.disparity.mode = DisparityConfig::Mode::kAuto;
    c.disparity.px = d.number("px", 0.0, -1000.0, 1000.0);
    c.disparity.altitudeM =
        d.has("altitude_m") ? d.number("altitude_m", 100.0, 0.5, 100000.0) : 0.0;
    if (d.has("px") && d.has("altitude_m")) {
      d.error("altitude_m", "give px or altitude_m as the start value, not both");
    }
  } else if (mode == "fixed") {
    c.disparity.mode = DisparityConfig::Mode::kFixed;
    c.disparity.px = d.number("px", 0.0, -1000.0, 1000.0);
    if (d.has("altitude_m")) d.error("altitude_m", "only with mode: altitude");
  } else {
    c.disparity.mode = DisparityConfig::Mode::kAltitude;
    if (!d.has("altitude_m")) d.error("altitude_m", "missing (required with mode: altitude)");
    c.disparity.altitudeM = d.number("altitude_m", 100.0, 0.5, 100000.0);
    if (d.has("px")) d.error("px", "only with mode: fixed");
  }
  d.finish();

  // align: the output geometry (RectifyOptions, daemon/align/rig_aligner.h).
  YamlSection al = top.section("align");
  c.align.mode = al.choice("mode", "rectified", {"rectified", "reference"}) == "reference"
                     ? AlignMode::kReference
                     : AlignMode::kRectified;
  c.align.referencePassthroughMaxPx =
      al.number("reference_passthrough_px", c.align.referencePassthroughMaxPx, 0.0, 1e6);
  if (al.has("reference_passthrough_px") && c.align.mode != AlignMode::kReference) {
    al.error("reference_passthrough_px", "only with mode: reference");
  }
  al.finish();

  YamlSection p = top.section("pipeline");
  c.pipeline.plumbing.rawFramesPerCamera =
      static_cast<std::size_t>(p.integer("raw_frames_per_camera", 8, 2, 256));
  c.pipeline.plumbing.alignedSets = static_cast<std::size_t>(p.integer("aligned_sets", 4, 1, 256));
  c.pipeline.plumbing.queueDepth = static_cast<std::size_t>(p.integer("queue_depth", 4, 1, 1024));
  bool allReplay = !c.cameras.empty();
  for (const auto& cam : c.cameras) allReplay = allReplay && cam.source == "replay";
  c.pipeline.plumbing.overflow =
      p.choice("overflow", allReplay ? "block" : "drop_newest", {"drop_newest", "block"}) == "block"
          ? OverflowPolicy::kBlock
          : OverflowPolicy::kDropNewest;
  c.pipeline.plumbing.pairingToleranceNs =
      static_cast<std::int64_t>(p.number("pairing_tolerance_ms", 0.0, 0.0, 10000.0) * 1e6);
  c.pipeline.alignment.remapper = p.choice("remap", "fast", {"fast", "opencv"});
  c.pipeline.plumbing.workerThreads = static_cast<int>(p.integer("worker_threads", 1, 0, 256));
  c.pipeline.plumbing.pairingMaxWaitNs =
      static_cast<std::int64_t>(p.number("pairing_max_wait_ms", 0.0, 0.0, 60000.0) * 1e6);
  p.finish();

  // tracker: the disparity tracker of `disparity.mode: auto` (TrackerOptions).
  YamlSection tr = top.section("tracker");
  TrackerOptions& to = c.pipeline.alignment.tracker;
  to.everyNFrames = static_cast<int>(tr.integer("every_n_frames", to.everyNFrames, 1, 100000));
  to.downscale = static_cast<int>(tr.integer("downscale", to.downscale, 1, 4));
  if (to.downscale == 3) tr.error("downscale", "must be 1, 2 or 4, got 3");
  to.band = tr.number("band", to.band, 0.01, 1.0);
  to.tileSize = static_cast<int>(tr.integer("tile_size", to.tileSize, 16, 256));
  if ((to.tileSize & (to.tileSize - 1)) != 0) {
    tr.error("tile_size",
             "must be a power of two in [16, 256], got " + std::to_string(to.tileSize));
  }
  to.minConfidence = tr.number("min_confidence", to.minConfidence, 0.0, 0.999);
  to.minPeakRatio = tr.number("min_peak_ratio", to.minPeakRatio, 0.0, 1e6);
  to.minTexture = tr.number("min_texture", to.minTexture, 0.0, 1e6);
  to.minTiles = static_cast<int>(tr.integer("min_tiles", to.minTiles, 1, 100000));
  to.groundClusterPx = tr.number("ground_cluster_px", to.groundClusterPx, 0.001, 1000.0);
  to.window = static_cast<int>(tr.integer("window", to.window, 1, 101));
  to.hampelK = tr.number("hampel_k", to.hampelK, 0.01, 1000.0);
  to.maxRatePxPerS = tr.number("max_rate_px_per_s", to.maxRatePxPerS, 0.001, 10000.0);
  to.maxClimbRateMps = tr.number("max_climb_rate_mps", to.maxClimbRateMps, 0.0, 1000.0);
  to.predictIntervals = tr.number("predict_intervals", to.predictIntervals, 0.0, 10.0);
  to.thresholdPx = tr.number("threshold_px", to.thresholdPx, 0.0, 1000.0);
  to.fitPlane = tr.boolean("fit_plane", to.fitPlane);
  tr.finish();
  c.pipeline.alignment.trackDisparity = c.disparity.mode == DisparityConfig::Mode::kAuto;

  // quality: per-set SSIM over the valid overlap (QualityOptions).
  YamlSection q = top.section("quality");
  QualityOptions& qo = c.pipeline.alignment.quality;
  qo.enabled = q.boolean("enabled", qo.enabled);
  qo.downscale = static_cast<int>(q.integer("downscale", qo.downscale, 1, 4));
  if (qo.downscale == 3) q.error("downscale", "must be 1, 2 or 4, got 3");
  qo.dataRange = q.number("data_range", qo.dataRange, 0.0, 1e9);
  qo.summaryWindow = static_cast<int>(q.integer("summary_window", qo.summaryWindow, 1, 100000));
  qo.flagBelow = q.number("flag_below", qo.flagBelow, -1.0, 1.0);
  q.finish();

  YamlSection s = top.section("storage");
  c.storage.root = resolve(s.string("root", "/var/lib/alignd"), configDir);
  const std::string fmt = s.choice("format", "pgm", {"pgm", "tiff", "png"});
  c.storage.format =
      parseImageFormat(fmt).isOk() ? parseImageFormat(fmt).value() : ImageFormat::kPgm;
  c.storage.pngLevel = static_cast<int>(s.integer("png_level", 1, 0, 9));
  c.storage.previewEvery = static_cast<int>(s.integer("preview_every", 0, 0, 1000000));
  const std::string codec = s.choice("tiff_compression", "none", {"none", "deflate", "zstd"});
  c.storage.tiffCodec =
      parseTiffCodec(codec).isOk() ? parseTiffCodec(codec).value() : TiffCodec::kNone;
  c.storage.tiffLevel = static_cast<int>(
      s.integer("tiff_level", 1, 1, c.storage.tiffCodec == TiffCodec::kZstd ? 19 : 9));
  c.storage.minFreeBytes = static_cast<std::uint64_t>(s.integer("min_free_mb", 300, 0, 1 << 24))
                           << 20;
  c.storage.freeCheckIntervalMs = s.integer("free_check_ms", 1000, 0, 3600 * 1000);
  const std::string fsync = s.choice("fsync", "index", {"none", "index", "every_frame"});
  c.storage.fsync =
      parseFsyncPolicy(fsync).isOk() ? parseFsyncPolicy(fsync).value() : FsyncPolicy::kIndex;
  c.storage.fsyncIntervalMs = s.integer("fsync_interval_ms", 1000, 0, 3600 * 1000);
  // raw: the frames as captured, beside the aligned ones (re-alignment later).
  YamlSection raw = s.section("raw");
  c.storage.rawEnabled = raw.boolean("enabled", false);
  const std::string rawFmt = raw.choice("format", fmt, {"pgm", "tiff", "png"});
  c.storage.rawFormat =
      parseImageFormat(rawFmt).isOk() ? parseImageFormat(rawFmt).value() : c.storage.format;
  raw.finish();
  s.finish();

  YamlSection h = top.section("health");
  c.socketPath = h.string("socket", c.socketPath);
  c.healthMaxClients = static_cast<int>(h.integer("max_clients", 32, 1, 1024));
  c.readyTimeoutS = h.number("ready_timeout_s", 30.0, 0.0, 3600.0);
  c.stallLimitS = h.number("stall_limit_s", 0.0, 0.0, 3600.0);
  h.finish();

  YamlSection l = top.section("log");
  c.logLevel = l.choice("level", "info", {"trace", "debug", "info", "warn", "error"});
  l.finish();

  // realtime: per thread role CPU affinity and SCHED_FIFO priority; mlockall.
  YamlSection rt = top.section("realtime");
  for (ThreadRole role :
       {ThreadRole::kCapture, ThreadRole::kPairing, ThreadRole::kAlign, ThreadRole::kWriter}) {
    YamlSection t = rt.section(std::string(threadRoleName(role)));
    ThreadRtPolicy& tp = c.realtime.of(role);
    const std::string cpus = t.string("cpus", "");
    if (!cpus.empty()) {
      auto list = parseCpuList(cpus, "");
      if (list)
        tp.cpus = list.value();
      else
        t.error("cpus", list.message());
    }
    tp.priority = static_cast<int>(t.integer("priority", 0, 0, 99));
    t.finish();
  }
  c.realtime.lockMemory = rt.boolean("mlockall", false);
  rt.finish();

  top.finish();
  if (!top.ok()) {
    std::string msg = "config '" + file + "':";
    for (const auto& e : top.errors()) msg += "\n  " + e;
    return Status::error(msg);
  }
  c.storage.cameras = static_cast<int>(c.cameras.size());
  return c;
}

Result<DaemonConfig> loadDaemonConfig(const std::string& file) {
  std::ifstream in(file);
  if (!in) return Status::error("config '" + file + "': cannot be read (missing or no permission)");
  std::stringstream ss;
  ss << in.rdbuf();
  const auto dir = std::filesystem::absolute(file).parent_path().string();
  return parseDaemonConfig(ss.str(), file, dir);
}

}  // namespace alignd
