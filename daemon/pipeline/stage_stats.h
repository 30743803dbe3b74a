#pragma once

#include <cstdint>

#include "daemon/core/relaxed_value.h"
#include "daemon/pipeline/latency_window.h"
#include "daemon/storage/session_writer.h"

namespace alignd {

// One statistics struct per stage: the stage's thread writes the fields, the
// pipeline's snapshot() copies the struct whole (RelaxedValue, LatencyWindow),
// and health and the run summary read that copy. A new counter is one line
// here and one where it is shown. The capture stage's are CaptureStats
// (capture_sink.h), the quality stage's QualityStageStats (set_quality.h).

// The align stage (align thread).
struct AlignStats {
  RelaxedValue<std::uint64_t> aligned;  // sets aligned
  // Sets dropped because every aligned buffer was taken (drop_newest).
  RelaxedValue<std::uint64_t> droppedNoAlignedBuffer;
  LatencyWindow time;  // time in the remaps per set
};

// The write stage (writer thread; notStored also from the align and quality
// threads, for a set their queue downstream refused).
struct WriteStats {
  RelaxedValue<std::uint64_t> written;    // sets stored
  RelaxedValue<std::uint64_t> notStored;  // paused, refused downstream or failed
  // Summed over sessions (the writer's own counters start again with each one).
  RelaxedValue<std::uint64_t> writeErrors;
  RelaxedValue<std::uint64_t> bytesWritten;
  RelaxedValue<std::uint64_t> fullEvents;  // times storage became full
  RelaxedValue<std::uint64_t> freeBytes;   // free for the writer at its last check
  RelaxedValue<StorageState> state{StorageState::kWriting};  // kFull: counted, not stored
  LatencyWindow latency;  // capture (host receive) -> all files written
};

}  // namespace alignd
