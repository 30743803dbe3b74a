#include "tests/support/process.h"

#include <fcntl.h>
#include <signal.h>
#include <stdlib.h>
#include <sys/file.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <fstream>
#include <functional>
#include <sstream>
#include <stdexcept>
#include <thread>

#include "tests/support/paths.h"

namespace alignd::test {

TempDir::TempDir(const std::string& prefix) {
  std::string tmpl = "/tmp/" + prefix + "-XXXXXX";
  if (mkdtemp(tmpl.data()) != nullptr) path_ = tmpl;
}

TempDir::~TempDir() {
  std::error_code ec;
  if (!path_.empty()) std::filesystem::remove_all(path_, ec);
}

Process::~Process() {
  if (pid_ > 0 && !reaped_) {
    ::kill(pid_, SIGKILL);
    waitpid(pid_, &status_, 0);
  }
}

bool Process::start(const std::vector<std::string>& argv, const std::filesystem::path& outputDir) {
  static int counter = 0;
  const std::string tag = std::to_string(getpid()) + "-" + std::to_string(counter++);
  stdout_ = outputDir / ("stdout-" + tag + ".txt");
  stderr_ = outputDir / ("stderr-" + tag + ".txt");
  std::vector<char*> args;
  for (const auto& a : argv) args.push_back(const_cast<char*>(a.c_str()));
  args.push_back(nullptr);
  pid_ = fork();
  if (pid_ < 0) return false;
  if (pid_ == 0) {
    const int out = ::open(stdout_.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    const int err = ::open(stderr_.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    if (out < 0 || err < 0) _exit(126);
    dup2(out, 1);
    dup2(err, 2);
    // Nothing else goes to the child: not these two, nor what the test runner
    // left open in the test (ctest's log file). mmdebstrap's apt download
    // failed with ctest's descriptor inherited.
    close_range(3, ~0U, 0);
    sigset_t none;
    sigemptyset(&none);
    sigprocmask(SIG_SETMASK, &none, nullptr);
    execv(args[0], args.data());
    _exit(127);
  }
  return true;
}

int Process::wait(std::chrono::milliseconds timeout) {
  if (pid_ <= 0) return -1;
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  while (!reaped_) {
    const pid_t r = waitpid(pid_, &status_, WNOHANG);
    if (r == pid_) {
      reaped_ = true;
      break;
    }
    if (std::chrono::steady_clock::now() > deadline) return -1;
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  if (WIFEXITED(status_)) return WEXITSTATUS(status_);
  if (WIFSIGNALED(status_)) return 128 + WTERMSIG(status_);
  return -1;
}

void Process::signal(int sig) const {
  if (pid_ > 0 && !reaped_) ::kill(pid_, sig);
}

bool Process::running() {
  return pid_ > 0 && !reaped_ && wait(std::chrono::milliseconds(0)) == -1;
}

std::string Process::out() const {
  return readFile(stdout_);
}
std::string Process::err() const {
  return readFile(stderr_);
}

RunResult run(const std::vector<std::string>& argv, std::chrono::milliseconds timeout) {
  TempDir dir("alignd-run");
  Process p;
  RunResult r;
  if (!p.start(argv, dir.path())) return r;
  r.code = p.wait(timeout);
  r.out = p.out();
  r.err = p.err();
  return r;
}

std::string binary(const std::string& relativeToBuildDir) {
  return std::string(ALIGND_BINARY_DIR) + "/" + relativeToBuildDir;
}
std::string alignd() {
  return binary("daemon/app/alignd");
}
std::string simulate() {
  return binary("tools/simulate/alignd-simulate");
}

namespace {

// An exclusive flock(2) on a file, released when closed (also when the
// process dies, so an interrupted run never leaves a flight locked).
class FileLock {
 public:
  explicit FileLock(const std::filesystem::path& path)
      : fd_(::open(path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644)) {
    if (fd_ < 0) throw std::runtime_error(path.string() + ": cannot open the lock file");
    while (::flock(fd_, LOCK_EX) != 0) {
      if (errno != EINTR) {
        ::close(fd_);
        throw std::runtime_error(path.string() + ": cannot lock");
      }
    }
  }
  ~FileLock() { ::close(fd_); }
  FileLock(const FileLock&) = delete;
  FileLock& operator=(const FileLock&) = delete;

 private:
  int fd_;
};

}  // namespace

std::filesystem::path flightCacheRoot() {
  const char* shared = std::getenv("ALIGND_TEST_FLIGHTS");
  if (shared != nullptr && *shared != '\0') return shared;
  return std::filesystem::path(ALIGND_BINARY_DIR) / "test-flights";
}

std::filesystem::path cachedFlight(const std::vector<std::string>& simulatorArgs) {
  std::string key;
  for (const auto& a : simulatorArgs) key += a + " ";
  const std::size_t hash = std::hash<std::string>{}(key);
  const std::filesystem::path dir = flightCacheRoot() / std::to_string(hash);
  if (std::filesystem::exists(dir / "complete")) return dir;
  std::filesystem::create_directories(dir.parent_path());
  // Test processes that need the same flight at the same time (ctest -j) wait
  // for the one that renders it instead of rendering it too.
  const FileLock lock(dir.string() + ".lock");
  if (std::filesystem::exists(dir / "complete")) return dir;
  std::error_code ec;
  std::filesystem::remove_all(dir, ec);
  // Build in a temporary directory, then rename: an interrupted run never
  // leaves a half-made flight under the final name.
  const std::filesystem::path tmp = dir.string() + ".tmp-" + std::to_string(getpid());
  std::filesystem::remove_all(tmp, ec);
  std::vector<std::string> argv = {simulate(), "--out", tmp.string()};
  argv.insert(argv.end(), simulatorArgs.begin(), simulatorArgs.end());
  const RunResult r = run(argv, std::chrono::minutes(10));
  if (r.code != 0) {
    throw std::runtime_error("alignd-simulate failed (" + std::to_string(r.code) + "): " + r.err);
  }
  std::ofstream(tmp / "complete") << key << "\n";
  std::filesystem::rename(tmp, dir, ec);
  if (ec && !std::filesystem::exists(dir / "complete")) {
    throw std::runtime_error("cannot move the flight into place: " + ec.message());
  }
  std::filesystem::remove_all(tmp, ec);
  return dir;
}

std::string readFile(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream os;
  os << in.rdbuf();
  return os.str();
}

std::string sessionFromOutput(const std::string& stdoutText) {
  const auto pos = stdoutText.find("session: ");
  if (pos == std::string::npos) return {};
  const auto end = stdoutText.find('\n', pos);
  return stdoutText.substr(pos + 9, end == std::string::npos ? std::string::npos : end - pos - 9);
}

}  // namespace alignd::test
