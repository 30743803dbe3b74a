#pragma once

#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "daemon/core/status.h"

namespace alignd {

// What this binary is and what it was built against; the library versions
// are those of the libraries loaded at run time.
struct BuildVersions {
  std::string alignd;       // project version
  std::string gitRevision;  // "unknown" outside a git checkout
  std::string buildType;    // Release, Debug, ... (+sanitizer)
  std::string opencv;       // cv::getVersionString()
  std::string aravis;       // arv_get_{major,minor,micro}_version(); "not built in"
  std::string libgpiod;     // gpiod_version_string(); "not built in"
};
BuildVersions buildVersions();
// The text of `alignd --version`.
std::string versionText();

// How a recording was made.
struct ProvenanceInput {
  std::vector<std::string> commandLine;  // argv as given
  std::string configFile;                // empty for `alignd replay`
  std::string calibration;               // the calibration file in use
  std::string calibrationExtrinsics;     // the two-file form's second file, or empty
  // What the aligned bytes depend on besides the calibration and each set's
  // disparity (index column disparity_exact): the "alignment" object that
  // `alignd replay --session` re-aligns with (see session_replay.h). Null: none.
  nlohmann::json alignment;
};

inline constexpr const char* kProvenanceFile = "provenance.json";

// Writes <sessionDir>/provenance.json (versions, UTC time, host, command line,
// the config file's path and full text, the calibration's path and a copy
// under <sessionDir>/calibration/, the alignment record) through a temporary file and a rename, so
// that it is either complete or absent. The error names the file and reason.
Status writeProvenance(const std::filesystem::path& sessionDir, const ProvenanceInput& input);

}  // namespace alignd
