#include "daemon/health/service_log.h"

#include <sys/stat.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <memory>
#include <mutex>

#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/sinks/systemd_sink.h>
#include <spdlog/spdlog.h>

namespace alignd {

namespace {

constexpr const char* kLoggerName = "alignd";

std::mutex gMutex;
LogTarget gRequested = LogTarget::kAuto;

LogTarget resolve(LogTarget target) {
  if (target != LogTarget::kAuto) return target;
  return stderrIsJournal() ? LogTarget::kJournal : LogTarget::kConsole;
}

LogTarget install(LogTarget requested) {
  const LogTarget target = resolve(requested);
  const auto level =
      spdlog::default_logger() ? spdlog::default_logger()->level() : spdlog::level::info;
  spdlog::sink_ptr sink;
  if (target == LogTarget::kJournal) {
    // enable_formatting=false: journald gets the bare message and its own
    // priority and time stamp.
    sink = std::make_shared<spdlog::sinks::systemd_sink_mt>(kLoggerName, false);
  } else {
    sink = std::make_shared<spdlog::sinks::stderr_color_sink_mt>();
  }
  auto logger = std::make_shared<spdlog::logger>(kLoggerName, std::move(sink));
  logger->set_level(level);
  logger->flush_on(spdlog::level::warn);
  // Drop a previous "alignd" logger so that the name can be registered again.
  spdlog::drop(kLoggerName);
  spdlog::set_default_logger(std::move(logger));
  return target;
}

}  // namespace

const char* toString(LogTarget target) {
  switch (target) {
    case LogTarget::kAuto:
      return "auto";
    case LogTarget::kJournal:
      return "journal";
    case LogTarget::kConsole:
      return "console";
  }
  return "unknown";
}

bool stderrIsJournal() {
  // systemd sets JOURNAL_STREAM=<device>:<inode> of the stream it connected
  // stdout/stderr to; it is inherited by children whose stderr may be
  // something else, hence the comparison (sd_journal_stream_fd(3)).
  const char* stream = std::getenv("JOURNAL_STREAM");
  if (stream == nullptr || stream[0] == '\0') return false;
  unsigned long long dev = 0;
  unsigned long long ino = 0;
  if (std::sscanf(stream, "%llu:%llu", &dev, &ino) != 2) return false;
  struct stat st {};
  if (fstat(STDERR_FILENO, &st) != 0) return false;
  return static_cast<unsigned long long>(st.st_dev) == dev &&
         static_cast<unsigned long long>(st.st_ino) == ino;
}

LogTarget setupLogging(LogTarget target) {
  std::lock_guard lock(gMutex);
  gRequested = target;
  return install(target);
}

LogTarget reopenLogs() {
  std::lock_guard lock(gMutex);
  if (auto old = spdlog::default_logger()) old->flush();
  return install(gRequested);
}

}  // namespace alignd
