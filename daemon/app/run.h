#pragma once

#include <array>
#include <memory>
#include <string>
#include <vector>

#include "daemon/app/daemon_config.h"
#include "daemon/pipeline/frame_source.h"
#include "drivers/gpio/rig_trigger.h"

namespace alignd {

// Exit codes of alignd (systemd's RestartPreventExitStatus=2 relies on them).
inline constexpr int kExitOk = 0;
inline constexpr int kExitRuntime = 1;  // a failure while running (source, storage)
inline constexpr int kExitUsage = 2;    // bad usage, config, calibration or input, before start

// Everything one run needs, from the config file or from `alignd replay`.
struct RunRequest {
  std::string calibration;
  std::string calibrationExtrinsics;  // two-file form when not empty
  // The rig's trigger line (config `trigger:`), created, not yet opened; null:
  // none. The sources were given its log(); declared first, so it outlives them.
  std::unique_ptr<RigTrigger> trigger;
  std::vector<std::unique_ptr<FrameSource>> sources;  // created, not yet opened
  DisparityConfig disparity;
  RectifyOptions align;  // output geometry (config `align:`, --align-mode)
  PipelineOptions pipeline;
  StorageOptions storage;
  // Each camera's pixel pitch (µm, config cameras[i].pixel_pitch_um; 0: not
  // given): with the output's focal length in pixels, the TIFF frames' EXIF
  // FocalLength and FocalPlaneX/YResolution.
  std::array<double, kMaxCameras> pixelPitchUm{};
  std::string socketPath;  // empty: no health socket
  int healthMaxClients = 32;
  double readyTimeoutS = 30.0;
  double stallLimitS = 0.0;  // 0: half of WatchdogSec
  RealtimePolicy realtime;   // per-thread CPUs/SCHED_FIFO, mlockall (config `realtime:`)
  // Provenance (session provenance.json): argv, and the config file when run from one.
  std::vector<std::string> commandLine;
  std::string configFile;
};

// Opens everything, runs until the sources end or SIGINT/SIGTERM, drains,
// closes the session and prints a summary. Returns the exit code.
int runAlignment(RunRequest request);

}  // namespace alignd
