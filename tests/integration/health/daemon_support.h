#pragma once

// Test-side helpers for the end-to-end tests: a synthetic flight rendered by
// the real alignd-simulate, the real alignd binary run as a child process and
// the real alignctl run as a command.

#include <fcntl.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <optional>
#include <sstream>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "tests/integration/health/test_support.h"
#include "tests/support/paths.h"

extern char** environ;

namespace alignd::test {

inline std::filesystem::path builtBinary(const std::string& relative) {
  return std::filesystem::path(ALIGND_BINARY_DIR) / relative;
}

inline std::string slurp(const std::filesystem::path& path) {
  std::ifstream in(path);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// Runs argv with stdout/stderr to files and the environment changed by
// `setEnv` (empty value: unset). Returns the pid, or -1.
inline pid_t spawn(const std::vector<std::string>& argv, const std::filesystem::path& out,
                   const std::filesystem::path& err,
                   const std::map<std::string, std::string>& setEnv = {}) {
  std::map<std::string, std::string> env;
  for (char** e = environ; *e != nullptr; ++e) {
    const std::string kv(*e);
    const auto eq = kv.find('=');
    if (eq != std::string::npos) env[kv.substr(0, eq)] = kv.substr(eq + 1);
  }
  // A test plays systemd only where it says so.
  for (const char* k : {"NOTIFY_SOCKET", "WATCHDOG_USEC", "WATCHDOG_PID", "JOURNAL_STREAM"}) {
    env.erase(k);
  }
  for (const auto& [k, v] : setEnv) {
    if (v.empty()) {
      env.erase(k);
    } else {
      env[k] = v;
    }
  }
  std::vector<std::string> envStrings;
  for (const auto& [k, v] : env) envStrings.push_back(k + "=" + v);
  std::vector<char*> envp;
  for (auto& s : envStrings) envp.push_back(s.data());
  envp.push_back(nullptr);
  std::vector<std::string> args = argv;
  std::vector<char*> argp;
  for (auto& s : args) argp.push_back(s.data());
  argp.push_back(nullptr);

  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  posix_spawn_file_actions_addopen(&actions, STDIN_FILENO, "/dev/null", O_RDONLY, 0);
  posix_spawn_file_actions_addopen(&actions, STDOUT_FILENO, out.c_str(),
                                   O_WRONLY | O_CREAT | O_TRUNC, 0644);
  posix_spawn_file_actions_addopen(&actions, STDERR_FILENO, err.c_str(),
                                   O_WRONLY | O_CREAT | O_TRUNC, 0644);
  pid_t pid = -1;
  const int rc = posix_spawn(&pid, argp[0], &actions, nullptr, argp.data(), envp.data());
  posix_spawn_file_actions_destroy(&actions);
  return rc == 0 ? pid : -1;
}

// Exit code, or 128 + signal, or -1 when it did not end within waitMs.
inline int waitExit(pid_t pid, int waitMs) {
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::milliseconds(waitMs);
  while (true) {
    int status = 0;
    const pid_t r = waitpid(pid, &status, WNOHANG);
    if (r == pid) {
      if (WIFEXITED(status)) return WEXITSTATUS(status);
      if (WIFSIGNALED(status)) return 128 + WTERMSIG(status);
    }
    if (r < 0) return -1;
    if (std::chrono::steady_clock::now() > deadline) return -1;
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
}

struct CommandResult {
  int code = -1;
  std::string out;
  std::string err;
};

// Runs a command to its end (bounded by kWaitMs; then killed).
inline CommandResult run(const std::vector<std::string>& argv, const std::filesystem::path& dir,
                         const std::map<std::string, std::string>& env = {}) {
  static int counter = 0;
  const std::string tag = std::to_string(getpid()) + "-" + std::to_string(counter++);
  const auto out = dir / ("cmd-" + tag + ".out");
  const auto err = dir / ("cmd-" + tag + ".err");
  CommandResult r;
  const pid_t pid = spawn(argv, out, err, env);
  if (pid < 0) return r;
  r.code = waitExit(pid, kWaitMs);
  if (r.code == -1) {
    kill(pid, SIGKILL);
    waitExit(pid, kWaitMs);
  }
  r.out = slurp(out);
  r.err = slurp(err);
  return r;
}

// A flight for the daemon: `frames` frame pairs per camera, made by cycling
// over the frames alignd-simulate rendered (symlinks), without timestamps
// (the replay paces by --rate) unless `timestampsNs` is given.
struct Flight {
  std::filesystem::path calibration;
  std::filesystem::path cam0;
  std::filesystem::path cam1;
};

// Renders a small flight once into `dir`/render (altitude 80 m). Empty
// calibration path on failure (the caller asserts).
// tests/support/process.h (alignd::test_support, not included here): the
// flight rendered once per test run and shared by the builds, so a sanitizer
// build does not render it with an instrumented simulator against this
// header's 10 s command limit.
std::filesystem::path cachedFlight(const std::vector<std::string>& simulatorArgs);

inline Flight renderFlight(const std::filesystem::path& /*dir*/, std::string& log) {
  Flight f;
  std::filesystem::path render;
  try {
    render = cachedFlight({"--frames", "12", "--width", "320", "--height", "256", "--supersample",
                           "1", "--altitude", "80"});
  } catch (const std::exception& e) {
    log = e.what();
    return f;
  }
  f.calibration = render / "calibration.yml";
  f.cam0 = render / "cam0";
  f.cam1 = render / "cam1";
  return f;
}

inline Flight cycledFlight(const Flight& rendered, const std::filesystem::path& dir, int frames,
                           const std::vector<std::int64_t>& timestampsNs = {}) {
  Flight f;
  f.calibration = rendered.calibration;
  for (int c = 0; c < 2; ++c) {
    const auto from = c == 0 ? rendered.cam0 : rendered.cam1;
    std::vector<std::filesystem::path> images;
    for (const auto& e : std::filesystem::directory_iterator(from)) {
      if (e.path().extension() == ".png") images.push_back(e.path());
    }
    std::sort(images.begin(), images.end());
    const auto to = dir / ("cam" + std::to_string(c));
    std::filesystem::create_directories(to);
    for (int i = 0; i < frames && !images.empty(); ++i) {
      char name[32];
      std::snprintf(name, sizeof name, "%06d.png", i);
      std::filesystem::create_symlink(images[static_cast<std::size_t>(i) % images.size()],
                                      to / name);
    }
    if (!timestampsNs.empty()) {
      std::ofstream ts(to / "timestamps.csv");
      ts << "frame,timestamp_ns\n";
      for (std::size_t i = 0; i < timestampsNs.size(); ++i)
        ts << i << ',' << timestampsNs[i] << '\n';
    }
    (c == 0 ? f.cam0 : f.cam1) = to;
  }
  return f;
}

// alignd replay as a child process.
class Daemon {
 public:
  Daemon(const std::filesystem::path& dir, const Flight& flight, std::vector<std::string> extra,
         const std::map<std::string, std::string>& env = {})
      : dir_(dir), socket_(dir / "alignd.sock"), out_(dir / "out") {
    std::vector<std::string> argv = {builtBinary("daemon/app/alignd").string(),
                                     "replay",
                                     "--calibration",
                                     flight.calibration.string(),
                                     "--camera",
                                     flight.cam0.string(),
                                     "--camera",
                                     flight.cam1.string(),
                                     "--out",
                                     out_.string(),
                                     "--socket",
                                     socket_.string()};
    argv.insert(argv.end(), extra.begin(), extra.end());
    pid_ = spawn(argv, dir / "alignd.stdout", dir / "alignd.stderr", env);
  }
  ~Daemon() {
    if (pid_ > 0 && exit_ < 0) {
      kill(pid_, SIGKILL);
      waitExit(pid_, kWaitMs);
    }
  }
  pid_t pid() const { return pid_; }
  const std::filesystem::path& socket() const { return socket_; }
  const std::filesystem::path& outRoot() const { return out_; }
  std::string stdoutText() const { return slurp(dir_ / "alignd.stdout"); }
  std::string stderrText() const { return slurp(dir_ / "alignd.stderr"); }

  // Waits for the socket to answer.
  bool waitForSocket() {
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::milliseconds(kWaitMs);
    while (std::chrono::steady_clock::now() < deadline) {
      LineClient c;
      if (c.connect(socket_) == 0) return true;
      if (waitpid(pid_, nullptr, WNOHANG) == pid_) return false;
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    return false;
  }
  std::optional<nlohmann::json> request(const std::string& line) {
    LineClient c;
    if (c.connect(socket_) != 0 || !c.request(line)) return std::nullopt;
    return c.readJson();
  }
  std::optional<nlohmann::json> status() { return request("status"); }
  // Polls status until pred(doc) holds (bounded by kWaitMs); the last document.
  template <typename Pred>
  std::optional<nlohmann::json> statusWhen(Pred pred) {
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::milliseconds(kWaitMs);
    std::optional<nlohmann::json> doc;
    while (std::chrono::steady_clock::now() < deadline) {
      doc = status();
      if (doc && pred(*doc)) return doc;
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    return std::nullopt;
  }
  // SIGTERM, then the exit code.
  int terminate() {
    kill(pid_, SIGTERM);
    exit_ = waitExit(pid_, kWaitMs);
    return exit_;
  }
  int waitForExit() {
    exit_ = waitExit(pid_, 6 * kWaitMs);
    return exit_;
  }

 private:
  std::filesystem::path dir_;
  std::filesystem::path socket_;
  std::filesystem::path out_;
  pid_t pid_ = -1;
  int exit_ = -1;
};

// index.csv of a session as rows of named columns.
inline std::vector<std::map<std::string, std::string>> readIndex(
    const std::filesystem::path& session) {
  std::ifstream in(session / "index.csv");
  std::vector<std::map<std::string, std::string>> rows;
  std::string line;
  std::vector<std::string> header;
  auto split = [](const std::string& s) {
    std::vector<std::string> out;
    std::stringstream ss(s);
    std::string cell;
    while (std::getline(ss, cell, ',')) out.push_back(cell);
    return out;
  };
  if (!std::getline(in, line)) return rows;
  header = split(line);
  while (std::getline(in, line)) {
    const auto cells = split(line);
    std::map<std::string, std::string> row;
    for (std::size_t i = 0; i < header.size() && i < cells.size(); ++i) row[header[i]] = cells[i];
    rows.push_back(std::move(row));
  }
  return rows;
}

inline std::size_t countFiles(const std::filesystem::path& dir) {
  std::size_t n = 0;
  std::error_code ec;
  for (const auto& e : std::filesystem::directory_iterator(dir, ec)) {
    if (e.is_regular_file() && e.path().filename().string().front() != '.') ++n;
  }
  return n;
}

}  // namespace alignd::test
