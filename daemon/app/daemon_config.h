#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <yaml-cpp/yaml.h>

#include "daemon/core/realtime.h"
#include "daemon/core/status.h"
#include "daemon/pipeline/pipeline.h"
#include "daemon/storage/session_writer.h"

namespace alignd {

// How the disparity in use is chosen at start. kAuto tracks it from the
// images (AlignmentSettings::trackDisparity), starting from px, or from f·B/Z
// when altitudeM > 0, else from 0.
struct DisparityConfig {
  enum class Mode { kFixed, kAltitude, kAuto } mode = Mode::kFixed;
  double px = 0.0;         // kFixed; kAuto: the start value
  double altitudeM = 0.0;  // kAltitude: d = f·B/Z; kAuto: the start (0: not given)
};

// One camera of the rig: the source's name and its own section.
struct CameraConfig {
  std::string source;         // "replay", "aravis", "v4l2"
  YAML::Node section;         // the mapping under the source's name
  std::string path;           // "cameras[i]" for messages
  double pixelPitchUm = 0.0;  // the sensor's pixel pitch (µm); 0: not given
};

// The whole daemon config (config/alignd.yaml documents every field).
struct DaemonConfig {
  std::string file;       // where it was read from
  std::string configDir;  // relative paths are relative to this
  std::string calibration;
  std::string calibrationExtrinsics;  // two-file form: intrinsics in `calibration`
  std::vector<CameraConfig> cameras;
  // The rig's trigger line (`trigger:`, the GPIO trigger's fields); a null node
  // when absent (test with IsMap()). Its fields are checked by makeGpioTrigger().
  YAML::Node trigger;
  DisparityConfig disparity;
  // `align:` mode (rectified | reference) and the reference passthrough threshold.
  RectifyOptions align;
  PipelineOptions pipeline;
  StorageOptions storage;
  std::string socketPath = "/run/alignd/alignd.sock";  // empty: no health socket
  int healthMaxClients = 32;
  double readyTimeoutS = 30.0;  // READY=1 (degraded) at the latest after this
  double stallLimitS = 0.0;     // 0: half of WatchdogSec
  std::string logLevel = "info";
  RealtimePolicy realtime;  // `realtime:` per-thread CPUs/SCHED_FIFO, mlockall
};

// Reads and validates the config file. The error names the file and every
// field that is wrong, one per line.
Result<DaemonConfig> loadDaemonConfig(const std::string& file);
// The same from a YAML text (tests); `file` is only used in messages.
Result<DaemonConfig> parseDaemonConfig(const std::string& yamlText, const std::string& file,
                                       const std::string& configDir);

}  // namespace alignd
