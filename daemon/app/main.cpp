// alignd: the on-board image alignment daemon.
//
//   alignd --config FILE [--out DIR] [--socket PATH]
//   alignd replay --calibration CAL.yml --camera SRC0 --camera SRC1 [...] --out DIR
//                 [--disparity PX | --altitude M | --disparity auto [--start-disparity PX |
//                 --altitude M]] [--rate FPS | --fast] [--format pgm|tiff|png]
//                 [--loop N] [--overflow block|drop_newest] [--inject-write-delay-ms MS]
//                 [--align-mode rectified|reference [--reference-passthrough-px PX]]
//                 [--store-raw]
//   alignd replay --session DIR --out OUT   re-aligns a session recorded with raw frames
//
// Exit codes: 0 done, 1 runtime failure, 2 bad usage/config/calibration/input
// (for --session: no raw frames recorded, a raw file missing, no alignment record;
// a raw file that does not decode ends the run with 1, naming it).
#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>
#include <opencv2/core/utility.hpp>

#include <CLI/CLI.hpp>
#include <cstdio>
#include <opencv2/core/version.hpp>

#include "daemon/app/daemon_config.h"
#include "daemon/app/provenance.h"
#include "daemon/app/run.h"
#include "daemon/app/session_replay.h"
#include "daemon/app/version.h"
#include "daemon/core/clock.h"
#include "daemon/health/service_log.h"
#include "drivers/replay/replay_source.h"
#ifdef ALIGND_HAVE_GPIO
#include "drivers/gpio/gpio_config.h"
#endif
#include "drivers/source_registry.h"

namespace {

void printVersion() {
  std::fputs(alignd::versionText().c_str(), stdout);
  const auto names = alignd::SourceRegistry::builtin().names();
  std::string list;
  for (const auto& n : names) list += (list.empty() ? "" : ", ") + n;
  std::printf("sources: %s\n", list.c_str());
}

// An error that stops the start: as it is on the terminal; under systemd into
// the journal at priority err (a line on stderr would land there at info).
void reportStartError(alignd::LogTarget target, const std::string& message) {
  if (target == alignd::LogTarget::kJournal) {
    spdlog::error("{}", message);
  } else {
    std::fprintf(stderr, "%s\n", message.c_str());
  }
}

bool setLogLevel(const std::string& level) {
  const auto l = spdlog::level::from_str(level);
  if (l == spdlog::level::off && level != "off") return false;
  spdlog::set_level(l);
  return true;
}

}  // namespace

int main(int argc, char** argv) {
#if defined(__SANITIZE_THREAD__)
  // ThreadSanitizer build: OpenCV's worker pool (Debian's TBB) is not built
  // with TSan, so its hand-overs would be reported as races; run OpenCV's
  // loops on the calling thread and let TSan check alignd's own threads.
  cv::setNumThreads(1);
#endif
  using namespace alignd;
  // Log lines go to journald under systemd, else to stderr; stdout carries
  // the run summary only.
  const LogTarget logTarget = setupLogging(LogTarget::kAuto);
  CLI::App app{"alignd: aligns the frames of a multi-aperture camera payload and stores them"};
  app.set_version_flag("--version", [] {
    printVersion();
    return std::string();
  });
  std::string configFile, outDir, socketPath, logLevel = "info";
  app.add_option("--config", configFile, "daemon config (YAML; see config/alignd.yaml)");
  app.add_option("--out", outDir, "output root (overrides storage.root)");
  app.add_option("--socket", socketPath, "health/control socket path (overrides health.socket)");
  app.add_option("--log-level", logLevel, "trace, debug, info, warn, error")
      ->check(CLI::IsMember({"trace", "debug", "info", "warn", "error"}));

  auto* replay = app.add_subcommand("replay", "align a recorded flight (no config file needed)");
  std::string calibration, extrinsics, format = "pgm", disparityText;
  std::vector<std::string> cameras;
  double altitude = 0.0, rate = 0.0;
  bool fast = false;
  int previewEvery = 0, pngLevel = 1;
  replay->add_option("--calibration", calibration,
                     "calibration (OpenCV YAML/XML: M1 D1 M2 D2 R T); required without --session");
  replay->add_option("--extrinsics", extrinsics, "extrinsics file of the two-file form (R T)");
  replay->add_option("--camera", cameras,
                     "a video file or image directory per camera; the first is the reference "
                     "(required without --session)");
  std::string sessionDir;
  bool storeRaw = false;
  replay->add_option("--session", sessionDir,
                     "re-align this recorded session from its raw frames, calibration copy and "
                     "recorded disparities (it must have been recorded with raw frames)");
  replay->add_flag("--store-raw", storeRaw,
                   "also store each camera's raw frame (raw/cam<i>/), for re-alignment later");
  replay->add_option("--out", outDir, "output root; a session directory is created under it")
      ->required();
  replay->add_option("--disparity", disparityText,
                     "fixed disparity in pixels, or 'auto': tracked from the images");
  auto* optAltitude =
      replay
          ->add_option("--altitude", altitude,
                       "altitude above flat ground (m): d = f*B/Z (with --disparity auto: the "
                       "start value)")
          ->check(CLI::PositiveNumber);
  double startDisparity = 0.0;
  auto* optStart = replay
                       ->add_option("--start-disparity", startDisparity,
                                    "with --disparity auto: the start value in pixels (default 0)")
                       ->check(CLI::Range(-999.0, 999.0));
  optStart->excludes(optAltitude);
  QualityOptions quality;
  TrackerOptions tracker;
  replay
      ->add_option("--track-every", tracker.everyNFrames,
                   "with --disparity auto: measure every Nth set (default 2)")
      ->check(CLI::Range(1, 100000));
  bool noQuality = false;
  replay->add_flag("--no-quality", noQuality, "no per-set SSIM");
  replay->add_option("--ssim-downscale", quality.downscale, "SSIM at 1/N resolution: 1, 2 or 4")
      ->check(CLI::IsMember({1, 2, 4}));
  replay
      ->add_option("--ssim-flag-below", quality.flagBelow,
                   "flag sets scoring below this in the index (default 0.80)")
      ->check(CLI::Range(-1.0, 1.0));
  auto* optRate = replay->add_option("--rate", rate, "replay at this many frames per second")
                      ->check(CLI::PositiveNumber);
  auto* optFast = replay->add_flag("--fast", fast, "as fast as possible");
  optRate->excludes(optFast);
  int loops = 1;
  replay->add_option("--loop", loops, "play the recording N times in a row (timestamps run on)")
      ->check(CLI::Range(1, 1000000));
  std::string overflow = "block";
  replay
      ->add_option(
          "--overflow", overflow,
          "full queue or pool: block (default: the replay waits, nothing is lost) or "
          "drop_newest (as live cameras: counted drops, capture never waits; not with --fast)")
      ->check(CLI::IsMember({"block", "drop_newest"}));
  int writeDelayMs = 0;
  replay
      ->add_option("--inject-write-delay-ms", writeDelayMs,
                   "fault injection: the writer sleeps this long before each frame set, "
                   "standing in for slow storage (default 0)")
      ->check(CLI::Range(0, 60000));
  replay->add_option("--format", format, "pgm, tiff or png")
      ->check(CLI::IsMember({"pgm", "tiff", "png"}));
  replay->add_option("--png-level", pngLevel, "PNG compression level 0..9")
      ->check(CLI::Range(0, 9));
  replay
      ->add_option("--preview-every", previewEvery,
                   "write an overlay preview of every Nth set (0: none)")
      ->check(CLI::NonNegativeNumber);
  replay->add_option("--socket", socketPath, "health/control socket path");
  std::string remapper = "fast";
  replay->add_option("--remap", remapper, "remap kernel: fast (default) or opencv (cv::remap)")
      ->check(CLI::IsMember({"fast", "opencv"}));
  int workerThreads = 1;
  replay
      ->add_option(
          "--worker-threads", workerThreads,
          "OpenCV worker threads: 1 (default) each stage on its own thread, 0 one per core")
      ->check(CLI::Range(0, 256));
  std::string alignMode = "rectified";
  double passthroughPx = RectifyOptions{}.referencePassthroughMaxPx;
  replay
      ->add_option("--align-mode", alignMode,
                   "output geometry: rectified (default) or reference (the reference camera's own)")
      ->check(CLI::IsMember({"rectified", "reference"}));
  replay
      ->add_option("--reference-passthrough-px", passthroughPx,
                   "with --align-mode reference: pass the reference image through unresampled "
                   "when undistorting it moves no pixel further than this (default 0.1)")
      ->check(CLI::NonNegativeNumber);
  std::int64_t minFreeMb = 300;
  std::string fsyncPolicy = "index";
  replay
      ->add_option("--min-free-mb", minFreeMb,
                   "stop writing while less than this is free (default 300; 0: until full)")
      ->check(CLI::NonNegativeNumber);
  replay->add_option("--fsync", fsyncPolicy, "durability: none, index (default) or every_frame")
      ->check(CLI::IsMember({"none", "index", "every_frame"}));

  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    const int code = app.exit(e);
    return code == 0 ? kExitOk : kExitUsage;
  }
  if (!setLogLevel(logLevel)) return kExitUsage;

  RunRequest request;
  request.commandLine.assign(argv, argv + argc);
  if (*replay && !sessionDir.empty()) {
    if (!calibration.empty() || !extrinsics.empty() || !cameras.empty() || !disparityText.empty() ||
        *optAltitude || *optStart) {
      std::fprintf(stderr,
                   "alignd replay: --session takes the calibration, the cameras and the "
                   "disparities from the session; --calibration, --extrinsics, --camera, "
                   "--disparity, --altitude and --start-disparity do not go with it\n");
      return kExitUsage;
    }
    SessionReplayArgs args;
    args.session = sessionDir;
    args.out = outDir;
    args.storeRaw = storeRaw;
    args.minFreeBytes = static_cast<std::uint64_t>(minFreeMb) << 20;
    args.fsync = parseFsyncPolicy(fsyncPolicy).value();
    args.socketPath = socketPath;
    auto built = sessionReplayRequest(args);
    if (!built) {
      std::fprintf(stderr, "alignd replay: %s\n", built.message().c_str());
      return kExitUsage;
    }
    RunRequest r = std::move(built).value();
    r.commandLine = request.commandLine;
    return runAlignment(std::move(r));
  }
  if (*replay) {
    if (calibration.empty()) {
      std::fprintf(stderr, "alignd replay: --calibration is required (or --session DIR)\n");
      return kExitUsage;
    }
    if (cameras.size() < 2) {
      std::fprintf(stderr, "alignd replay: at least two --camera sources are needed\n");
      return kExitUsage;
    }
    request.calibration = calibration;
    request.calibrationExtrinsics = extrinsics;
    const std::int64_t epoch = realtimeNs();
    for (std::size_t i = 0; i < cameras.size(); ++i) {
      ReplayOptions o;
      o.camera = static_cast<int>(i);
      o.path = cameras[i];
      o.fast = fast;
      o.rateFps = rate;
      o.epochRealtimeNs = epoch;
      o.loops = loops;
      request.sources.push_back(std::make_unique<ReplaySource>(o));
    }
    const bool autoDisparity = disparityText == "auto";
    if (!autoDisparity && *optStart) {
      std::fprintf(stderr, "alignd replay: --start-disparity needs --disparity auto\n");
      return kExitUsage;
    }
    if (!autoDisparity && !disparityText.empty() && *optAltitude) {
      std::fprintf(stderr, "alignd replay: --disparity PX and --altitude exclude each other\n");
      return kExitUsage;
    }
    if (autoDisparity) {
      request.disparity.mode = DisparityConfig::Mode::kAuto;
      request.disparity.px = startDisparity;
      request.disparity.altitudeM = *optAltitude ? altitude : 0.0;
    } else if (!disparityText.empty()) {
      char* end = nullptr;
      const double px = std::strtod(disparityText.c_str(), &end);
      if (end == disparityText.c_str() || *end != '\0' || !(px > -1000 && px < 1000)) {
        std::fprintf(stderr, "alignd replay: --disparity: '%s' is not a number of pixels\n",
                     disparityText.c_str());
        return kExitUsage;
      }
      request.disparity.mode = DisparityConfig::Mode::kFixed;
      request.disparity.px = px;
    } else if (*optAltitude) {
      request.disparity.mode = DisparityConfig::Mode::kAltitude;
      request.disparity.altitudeM = altitude;
    }
    quality.enabled = !noQuality;
    request.pipeline.alignment.quality = quality;
    request.pipeline.alignment.tracker = tracker;
    // A recorded flight loses nothing: the replay waits for the pipeline;
    // `--overflow drop_newest` makes it behave as live cameras (a fast replay would
    // then end at the first full pool, so that needs a paced one).
    if (overflow == "drop_newest" && fast) {
      std::fprintf(stderr,
                   "alignd replay: --overflow drop_newest needs a paced replay, not --fast\n");
      return kExitUsage;
    }
    request.pipeline.plumbing.overflow =
        overflow == "drop_newest" ? OverflowPolicy::kDropNewest : OverflowPolicy::kBlock;
    request.pipeline.faults.writeDelayMs = writeDelayMs;
    request.pipeline.alignment.remapper = remapper;
    request.pipeline.plumbing.workerThreads = workerThreads;
    request.align.mode = alignMode == "reference" ? AlignMode::kReference : AlignMode::kRectified;
    request.align.referencePassthroughMaxPx = passthroughPx;
    request.storage.root = outDir;
    request.storage.format = parseImageFormat(format).value();
    request.storage.pngLevel = pngLevel;
    request.storage.previewEvery = previewEvery;
    request.storage.minFreeBytes = static_cast<std::uint64_t>(minFreeMb) << 20;
    request.storage.fsync = parseFsyncPolicy(fsyncPolicy).value();
    request.storage.rawEnabled = storeRaw;
    request.storage.rawFormat = request.storage.format;
    request.socketPath = socketPath;
    return runAlignment(std::move(request));
  }

  if (configFile.empty()) {
    reportStartError(logTarget,
                     "alignd: --config FILE or the 'replay' subcommand is needed (see --help)");
    return kExitUsage;
  }
  auto config = loadDaemonConfig(configFile);
  if (!config) {
    reportStartError(logTarget, "alignd: " + config.message());
    return kExitUsage;
  }
  DaemonConfig& c = config.value();
  if (!setLogLevel(c.logLevel)) return kExitUsage;
  request.calibration = c.calibration;
  request.calibrationExtrinsics = c.calibrationExtrinsics;
  const std::int64_t epoch = realtimeNs();
  auto errors = std::make_shared<std::vector<std::string>>();
  // The trigger first: the sources are given its log.
  if (c.trigger.IsMap()) {
#ifdef ALIGND_HAVE_GPIO
    YamlSection section(c.trigger, "trigger", errors);
    request.trigger = makeGpioTrigger(section);
#else
    errors->push_back("field 'trigger': this build has no GPIO trigger (libgpiod)");
#endif
  }
  for (std::size_t i = 0; i < c.cameras.size(); ++i) {
    const CameraConfig& cam = c.cameras[i];
    if (!SourceRegistry::builtin().has(cam.source)) {
      errors->push_back("field '" + cam.path + ".source': '" + cam.source +
                        "' is not in this build");
      continue;
    }
    YamlSection section(cam.section, cam.path + "." + cam.source, errors);
    SourceContext ctx;
    ctx.camera = static_cast<int>(i);
    ctx.configDir = c.configDir;
    ctx.epochRealtimeNs = epoch;
    if (request.trigger != nullptr) ctx.triggers = &request.trigger->log();
    auto src = SourceRegistry::builtin().create(cam.source, section, ctx);
    if (src) request.sources.push_back(std::move(src));
  }
  if (!errors->empty()) {
    std::string msg = "alignd: config '" + c.file + "':";
    for (const auto& e : *errors) msg += "\n  " + e;
    reportStartError(logTarget, msg);
    return kExitUsage;
  }
  request.disparity = c.disparity;
  request.align = c.align;
  request.pipeline = c.pipeline;
  request.storage = c.storage;
  for (std::size_t i = 0; i < c.cameras.size() && i < request.pixelPitchUm.size(); ++i) {
    request.pixelPitchUm[i] = c.cameras[i].pixelPitchUm;
  }
  if (!outDir.empty()) request.storage.root = outDir;
  request.socketPath = socketPath.empty() ? c.socketPath : socketPath;
  request.healthMaxClients = c.healthMaxClients;
  request.readyTimeoutS = c.readyTimeoutS;
  request.stallLimitS = c.stallLimitS;
  request.realtime = c.realtime;
  request.configFile = c.file;
  return runAlignment(std::move(request));
}
