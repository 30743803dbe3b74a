#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <yaml-cpp/yaml.h>

#include "daemon/core/status.h"
#include "daemon/pipeline/pipeline.h"
#include "daemon/storage/session_writer.h"

namespace alignd {

// How the disparity in use is chosen at start.
struct DisparityConfig {
  enum class Mode { kFixed, kAltitude } mode = Mode::kFixed;
  double px = 0.0;         // kFixed
  double altitudeM = 0.0;  // kAltitude: d = f·B/Z
};

// One camera of the rig: the source's name and its own section.
struct CameraConfig {
  std::string source;  // "replay", "aravis", "v4l2"
  YAML::Node section;  // the mapping under the source's name
  std::string path;    // "cameras[i]" for messages
};

// The whole daemon config (config/alignd.yaml documents every field).
struct DaemonConfig {
  std::string file;       // where it was read from
  std::string configDir;  // relative paths are relative to this
  std::string calibration;
  std::string calibrationExtrinsics;  // two-file form: intrinsics in `calibration`
  std::vector<CameraConfig> cameras;
  DisparityConfig disparity;
  PipelineOptions pipeline;
  StorageOptions storage;
  std::string socketPath = "/run/alignd/alignd.sock";  // empty: no health socket
  std::string logLevel = "info";
};

// Reads and validates the config file. The error names the file and every
// field that is wrong, one per line.
Result<DaemonConfig> loadDaemonConfig(const std::string& file);
// The same from a YAML text (tests); `file` is only used in messages.
Result<DaemonConfig> parseDaemonConfig(const std::string& yamlText, const std::string& file,
                                       const std::string& configDir);

}  // namespace alignd
