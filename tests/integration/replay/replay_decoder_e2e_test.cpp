// The replay decode module end to end: the built alignd binary links neither
// OpenCV imgcodecs nor videoio (directly or through any library it links), a
// PGM flight replays without the module, and an input that needs the module
// fails, when it cannot be loaded, with a message naming its path and the
// loader's reason. Real binaries, real files, real readelf/ldd.

#include <gtest/gtest.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include "tests/support/process.h"

namespace alignd {
namespace {

namespace fs = std::filesystem;
using test::run;
using test::RunResult;
using test::TempDir;

constexpr int kFrames = 6;
constexpr const char* kEnv = "ALIGND_REPLAY_DECODER";

fs::path flight(const std::string& format) {
  return test::cachedFlight({"--frames", std::to_string(kFrames), "--altitude", "80", "--width",
                             "320", "--height", "256", "--supersample", "1", "--seed", "5",
                             "--format", format});
}

std::string module() {
  return test::binary("drivers/replay/alignd-replay-decode.so");
}

// The DT_NEEDED entries of an ELF file, from `readelf -d`.
std::set<std::string> needed(const std::string& elf) {
  const RunResult r = run({"/usr/bin/readelf", "-d", "-W", elf});
  EXPECT_EQ(r.code, 0) << r.err;
  std::set<std::string> out;
  std::istringstream in(r.out);
  for (std::string line; std::getline(in, line);) {
    if (line.find("(NEEDED)") == std::string::npos) continue;
    const auto open = line.find('[');
    const auto close = line.find(']', open);
    if (open != std::string::npos && close != std::string::npos) {
      out.insert(line.substr(open + 1, close - open - 1));
    }
  }
  return out;
}

// Every shared library the dynamic loader maps for `elf` (transitively), from ldd.
std::set<std::string> loaded(const std::string& elf) {
  const RunResult r = run({"/usr/bin/ldd", elf});
  EXPECT_EQ(r.code, 0) << r.err;
  std::set<std::string> out;
  std::istringstream in(r.out);
  for (std::string line; std::getline(in, line);) {
    std::istringstream words(line);
    std::string name;
    if (words >> name) out.insert(name);
  }
  return out;
}

bool anyContains(const std::set<std::string>& names, const std::string& part) {
  for (const auto& n : names) {
    if (n.find(part) != std::string::npos) return true;
  }
  return false;
}

// Sets an environment variable for the child processes of one test.
class ScopedEnv {
 public:
  ScopedEnv(const char* name, const std::string& value) : name_(name) {
    ::setenv(name, value.c_str(), 1);
  }
  ~ScopedEnv() { ::unsetenv(name_); }
  ScopedEnv(const ScopedEnv&) = delete;
  ScopedEnv& operator=(const ScopedEnv&) = delete;

 private:
  const char* name_;
};

RunResult replay(const fs::path& f, const fs::path& cam0, const fs::path& cam1,
                 const fs::path& out) {
  return run({test::alignd(), "replay", "--calibration", (f / "calibration.yml").string(),
              "--camera", cam0.string(), "--camera", cam1.string(), "--out", out.string(),
              "--altitude", "80", "--fast"});
}

TEST(ReplayDecoder, AligndNeedsNeitherImgcodecsNorVideoio) {
  const std::set<std::string> direct = needed(test::alignd());
  ASSERT_FALSE(direct.empty()) << "no DT_NEEDED entries read from " << test::alignd();
  EXPECT_TRUE(anyContains(direct, "libopencv_core")) << "the parse sees OpenCV core";
  EXPECT_FALSE(anyContains(direct, "libopencv_imgcodecs"));
  EXPECT_FALSE(anyContains(direct, "libopencv_videoio"));

  const std::set<std::string> all = loaded(test::alignd());
  EXPECT_GT(all.size(), direct.size()) << "ldd lists the libraries' own dependencies too";
  EXPECT_FALSE(anyContains(all, "libopencv_imgcodecs")) << "through a library alignd links";
  EXPECT_FALSE(anyContains(all, "libopencv_videoio")) << "through a library alignd links";
  EXPECT_FALSE(anyContains(all, "libavcodec"));
  EXPECT_FALSE(anyContains(all, "libgdal"));

  // The same check finds them in the module, which is where they went.
  const std::set<std::string> inModule = needed(module());
  EXPECT_TRUE(anyContains(inModule, "libopencv_imgcodecs")) << module();
  EXPECT_TRUE(anyContains(inModule, "libopencv_videoio")) << module();
}

TEST(ReplayDecoder, PgmFlightReplaysWithoutTheModule) {
  const fs::path f = flight("pgm");
  ScopedEnv env(kEnv, "/nonexistent/alignd-replay-decode.so");
  TempDir out("alignd-decoder");
  const RunResult r = replay(f, f / "cam0", f / "cam1", out.path());
  ASSERT_EQ(r.code, 0) << r.out << r.err;
  EXPECT_NE(r.out.find("sets: " + std::to_string(kFrames) + " paired"), std::string::npos) << r.out;
  EXPECT_EQ(r.err.find("/nonexistent"), std::string::npos) << r.err;
}

TEST(ReplayDecoder, PngFlightWithoutTheModuleIsRefusedNamingItsPath) {
  const fs::path f = flight("png");
  const std::string missing = "/nonexistent/alignd-replay-decode.so";
  ScopedEnv env(kEnv, missing);
  TempDir out("alignd-decoder");
  const RunResult r = replay(f, f / "cam0", f / "cam1", out.path());
  EXPECT_EQ(r.code, 2) << r.out << r.err;
  EXPECT_NE(r.err.find(missing), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("cannot open shared object file"), std::string::npos)
      << "dlerror()'s reason: " << r.err;
  EXPECT_NE(r.err.find("000000.png"), std::string::npos) << "the file that needed it: " << r.err;
}

TEST(ReplayDecoder, VideoReplaysThroughTheModuleAndFailsClearlyWithoutIt) {
  if (std::system("ffmpeg -version >/dev/null 2>&1") != 0) {
    GTEST_SKIP() << "ffmpeg not installed (tools/install-deps test)";
  }
  const fs::path f = flight("pgm");
  TempDir work("alignd-decoder");
  for (const char* cam : {"cam0", "cam1"}) {
    const std::string cmd = "ffmpeg -v error -y -framerate 10 -i '" +
                            (f / cam / "%06d.pgm").string() + "' -c:v ffv1 '" +
                            (work / (std::string(cam) + ".mkv")).string() + "'";
    ASSERT_EQ(std::system(cmd.c_str()), 0) << cmd;
  }
  {
    const RunResult r = replay(f, work / "cam0.mkv", work / "cam1.mkv", work / "ok");
    ASSERT_EQ(r.code, 0) << r.out << r.err;
    EXPECT_NE(r.out.find("sets: " + std::to_string(kFrames) + " paired"), std::string::npos)
        << r.out;
  }
  {
    // Something that is not a loadable module: dlerror() says so, the path is named.
    const fs::path bogus = work / "not-a-module.so";
    { std::ofstream(bogus) << "not an ELF file"; }
    ScopedEnv env(kEnv, bogus.string());
    const RunResult r = replay(f, work / "cam0.mkv", work / "cam1.mkv", work / "bad");
    EXPECT_EQ(r.code, 2) << r.out << r.err;
    EXPECT_NE(r.err.find(bogus.string()), std::string::npos) << r.err;
    EXPECT_NE(r.err.find("cam0.mkv"), std::string::npos) << r.err;
    EXPECT_FALSE(fs::exists(work / "bad") && !fs::is_empty(work / "bad"))
        << "refused input leaves no session";
  }
}

}  // namespace
}  // namespace alignd
