#pragma once

// Test-side helpers for integration tests that run the real binaries: a child
// process with its output captured to files, a temporary directory, and a
// cached synthetic flight made by the real simulator.

#include <sys/types.h>

#include <chrono>
#include <filesystem>
#include <string>
#include <vector>

namespace alignd::test {

// A temporary directory under /tmp, removed with everything in it.
class TempDir {
 public:
  explicit TempDir(const std::string& prefix = "alignd-test");
  ~TempDir();
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;
  const std::filesystem::path& path() const { return path_; }
  std::filesystem::path operator/(const std::string& name) const { return path_ / name; }

 private:
  std::filesystem::path path_;
};

// A child process (fork + execv) with stdout and stderr captured to files.
class Process {
 public:
  Process() = default;
  ~Process();  // kills (SIGKILL) and reaps a child that is still running
  Process(const Process&) = delete;
  Process& operator=(const Process&) = delete;

  // Starts argv[0] (a path) with the given arguments. False if fork/exec failed.
  bool start(const std::vector<std::string>& argv, const std::filesystem::path& outputDir);
  // Waits up to `timeout`; returns the exit code, 128+signal if killed by a
  // signal, or -1 on timeout (the child is then left running).
  int wait(std::chrono::milliseconds timeout);
  void signal(int sig) const;
  bool running();
  pid_t pid() const { return pid_; }
  std::string out() const;  // everything written to stdout so far
  std::string err() const;  // everything written to stderr so far

 private:
  pid_t pid_ = -1;
  int status_ = 0;
  bool reaped_ = false;
  std::filesystem::path stdout_, stderr_;
};

// Runs a process to completion (bounded by `timeout`, a liveness limit).
struct RunResult {
  int code = -1;
  std::string out, err;
};
RunResult run(const std::vector<std::string>& argv,
              std::chrono::milliseconds timeout = std::chrono::minutes(5));

// Paths of the built binaries.
std::string binary(const std::string& relativeToBuildDir);
std::string alignd();    // daemon/app/alignd
std::string simulate();  // tools/simulate/alignd-simulate

// A synthetic flight made by alignd-simulate with the given arguments, cached
// under the build directory by a key derived from them (so a test binary
// makes it once and a rerun reuses it). Aborts the test (FAIL) if the
// simulator fails. Returns the flight directory. Concurrent test processes
// asking for the same flight wait for the one rendering it.
std::filesystem::path cachedFlight(const std::vector<std::string>& simulatorArgs);

// Where cachedFlight keeps its flights: test-flights in the build directory,
// or the directory in ALIGND_TEST_FLIGHTS when that is set. The simulator is
// deterministic, so builds of one source tree can share it (a sanitizer build
// then replays the flights the release build rendered, instead of rendering
// them again with an instrumented simulator).
std::filesystem::path flightCacheRoot();

std::string readFile(const std::filesystem::path& path);

// The session directory from alignd's output (its "session: DIR" line); ""
// when there is none.
std::string sessionFromOutput(const std::string& stdoutText);

}  // namespace alignd::test
