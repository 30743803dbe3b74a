#pragma once

// Re-alignment of a recorded session (`alignd replay --session DIR --out OUT`).
//
// A session recorded with storage.raw (or `alignd replay --store-raw`) holds,
// besides the aligned frames, everything the aligned bytes depend on:
//   raw/cam<i>/<seq>.<ext>   each camera's frame as captured (index raw_cam<i>)
//   index.csv                per set: seq, timestamps, disparity_source and
//                            disparity_exact (the disparity of the maps, exact)
//   calibration/             the calibration copy (provenance.json "calibration")
//   provenance.json          "alignment": remap kernel, output format and its
//                            options, output size, quality options
// The re-alignment replays the raw frames in index order through the same
// ReplaySource and Pipeline as any replay, with RealignmentMode::recordedSets
// giving each set its recorded seq and disparity (maps rebuilt per distinct
// value), and writes a new session under OUT whose aligned files equal the
// recorded ones byte for byte (same build, same kernel).

#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>

#include "daemon/align/rig_aligner.h"
#include "daemon/app/run.h"
#include "daemon/core/status.h"

namespace alignd {

// The provenance "alignment" object of a run (written into every session).
nlohmann::json alignmentRecord(const RunRequest& request, const RigAligner& aligner);

// The command line's part of a re-alignment.
struct SessionReplayArgs {
  std::filesystem::path session;  // the recorded session directory
  std::filesystem::path out;      // output root; the new session is created under it
  bool storeRaw = false;          // store the raw frames again
  std::uint64_t minFreeBytes = 300ull << 20;
  FsyncPolicy fsync = FsyncPolicy::kIndex;
  std::string socketPath;
};

// Builds the run of a re-alignment: checks the session (index with raw frame
// and disparity_exact columns, provenance.json with its alignment record, the
// calibration copy, every raw file the index names) and returns the request for
// runAlignment(). The error names the session directory (or the file) and the
// reason: no raw frames recorded, a raw file missing, no alignment record, a
// calibration that gives another output size, ... (exit code kExitUsage).
Result<RunRequest> sessionReplayRequest(const SessionReplayArgs& args);

}  // namespace alignd
