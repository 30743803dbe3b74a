#pragma once

#include <string_view>

namespace alignd {

// Where the daemon's log lines go.
enum class LogTarget {
  kAuto,     // journald when stderr is the journal (JOURNAL_STREAM), the terminal otherwise
  kJournal,  // journald, through sd_journal_send (spdlog's systemd sink)
  kConsole,  // stderr, with time stamps
};

const char* toString(LogTarget target);

// Installs the default spdlog logger "alignd" for the target and returns the
// target it chose. Under systemd (stderr connected to the journal, as systemd
// sets JOURNAL_STREAM), the lines go to journald with their priority and
// SYSLOG_IDENTIFIER=alignd and without a time stamp of their own (journald
// stamps them); otherwise to stderr with a time stamp. The level of the
// previous default logger is kept.
//
// Thread safety: call from the main thread, before or after other threads
// log (spdlog swaps the default logger atomically; a line logged during the
// swap goes to either logger).
LogTarget setupLogging(LogTarget target = LogTarget::kAuto);

// SIGHUP: flushes, and installs the logger again for the target chosen at
// setupLogging() (a journal that was restarted, or a stderr that was
// redirected, is picked up again). Returns the target in use.
LogTarget reopenLogs();

// True when stderr is the stream systemd connected to the journal.
bool stderrIsJournal();

}  // namespace alignd
