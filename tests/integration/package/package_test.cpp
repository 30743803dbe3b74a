// The Debian package of this build directory: `cpack -G DEB` makes it; its
// contents, conffile and Depends are read back with dpkg-deb; it is unpacked
// into a throwaway root (dpkg-deb -x: the files as `apt-get install` would
// place them, without running the maintainer scripts or resolving Depends,
// which a root without Debian's archive cannot) where the installed alignd
// runs and `systemd-analyze verify --root` checks the installed unit.
#include <gtest/gtest.h>

#include <filesystem>
#include <set>
#include <sstream>
#include <string>

#include "tests/support/process.h"

namespace alignd {
namespace {

namespace fs = std::filesystem;
using test::run;
using test::RunResult;
using test::TempDir;

bool onPath(const std::string& tool) {
  return run({"/bin/sh", "-c", "command -v " + tool}).code == 0;
}

class Package : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    if (std::string(ALIGND_TEST_PREFIX) != "/usr") {
      skip_ = "this build directory has CMAKE_INSTALL_PREFIX=" ALIGND_TEST_PREFIX
              " (the package needs /usr)";
      return;
    }
    if (!onPath("dpkg-deb") || !onPath("dpkg-shlibdeps")) {
      skip_ = "dpkg-deb/dpkg-shlibdeps missing (apt-get install dpkg-dev)";
      return;
    }
    out_ = new TempDir("alignd-package");
    const RunResult r = run(
        {ALIGND_TEST_CPACK, "-G", "DEB", "--config",
         std::string(ALIGND_TEST_BUILD_DIR) + "/CPackConfig.cmake", "-B", out_->path().string()},
        std::chrono::minutes(8));
    ASSERT_EQ(r.code, 0) << r.out << r.err;
    for (const auto& e : fs::directory_iterator(out_->path())) {
      if (e.path().extension() == ".deb") deb_ = e.path().string();
    }
    ASSERT_FALSE(deb_.empty()) << r.out;
  }
  static void TearDownTestSuite() {
    delete out_;
    out_ = nullptr;
  }
  void SetUp() override {
    if (!skip_.empty()) GTEST_SKIP() << skip_;
    ASSERT_FALSE(deb_.empty());
  }
  static std::string field(const std::string& name) {
    const RunResult r = run({"/usr/bin/dpkg-deb", "-f", deb_, name});
    EXPECT_EQ(r.code, 0) << r.err;
    return r.out;
  }
  static inline TempDir* out_ = nullptr;
  static inline std::string deb_;
  static inline std::string skip_;
};

std::set<std::string> packageNames(const std::string& depends) {
  std::set<std::string> names;
  std::stringstream ss(depends);
  std::string item;
  while (std::getline(ss, item, ',')) {
    const auto b = item.find_first_not_of(" \n");
    if (b == std::string::npos) continue;
    const auto e = item.find_first_of(" (\n", b);
    names.insert(item.substr(b, e - b));
  }
  return names;
}

TEST_F(Package, HoldsTheBinariesUnitEntriesAndConfig) {
  const RunResult r = run({"/usr/bin/dpkg-deb", "-c", deb_});
  ASSERT_EQ(r.code, 0) << r.err;
  for (const char* f : {"./usr/bin/alignd", "./usr/bin/alignctl", "./usr/bin/alignd-simulate",
                        "./usr/bin/alignd-eval", "./usr/bin/alignd-calibrate",
                        "./usr/lib/systemd/system/alignd.service",
                        "./usr/lib/sysusers.d/alignd.conf", "./usr/lib/tmpfiles.d/alignd.conf",
                        "./etc/alignd/alignd.yaml", "./usr/share/doc/alignd/copyright"}) {
    EXPECT_NE(r.out.find(std::string(f) + "\n"), std::string::npos) << f << " missing:\n" << r.out;
  }
  const RunResult c = run({"/usr/bin/dpkg-deb", "-I", deb_, "conffiles"});
  ASSERT_EQ(c.code, 0) << c.err;
  EXPECT_EQ(c.out, "/etc/alignd/alignd.yaml\n");
  EXPECT_EQ(field("Package"), "alignd\n");
  EXPECT_EQ(field("Version"), std::string(ALIGND_TEST_VERSION) + "\n");
}

TEST_F(Package, DeclaresItsLibrariesAndTheCrossListMatches) {
  const std::set<std::string> names = packageNames(field("Depends"));
  for (const char* p : {"libopencv-core406", "libopencv-imgcodecs406", "libaravis-0.8-0",
                        "libgpiod2", "libyaml-cpp0.7", "libsystemd0", "libc6"}) {
    EXPECT_TRUE(names.count(p)) << p << " not in Depends";
  }
  // A cross build cannot run dpkg-shlibdeps; its list must name the same packages.
  EXPECT_EQ(packageNames(ALIGND_TEST_CROSS_DEPENDS), names)
      << "update ALIGND_DEB_CROSS_DEPENDS in cmake/Packaging.cmake to: " << field("Depends");
}

TEST_F(Package, InstalledIntoAThrowawayRootRunsAndItsUnitVerifies) {
  TempDir root("alignd-pkgroot");
  const RunResult x = run({"/usr/bin/dpkg-deb", "-x", deb_, root.path().string()});
  ASSERT_EQ(x.code, 0) << x.err;
  const RunResult v = run({(root.path() / "usr/bin/alignd").string(), "--version"});
  ASSERT_EQ(v.code, 0) << v.err;
  EXPECT_EQ(v.out.rfind("alignd " ALIGND_TEST_VERSION " (git ", 0), 0u) << v.out;
  for (const char* lib : {"\nOpenCV ", "\nAravis ", "\nlibgpiod "}) {
    EXPECT_NE(v.out.find(lib), std::string::npos) << lib << " missing:\n" << v.out;
  }
  if (!onPath("systemd-analyze"))
    GTEST_SKIP() << "systemd-analyze missing (apt-get install systemd)";
  // The root has no systemd of its own: give it the machine's targets.
  const fs::path units = root.path() / "usr/lib/systemd/system";
  const RunResult cp = run({"/bin/cp", "-an", "/usr/lib/systemd/system/.", units.string()});
  ASSERT_EQ(cp.code, 0) << cp.err;
  const RunResult ok =
      run({"/usr/bin/systemd-analyze", "verify", "--man=no", "--root=" + root.path().string(),
           "/usr/lib/systemd/system/alignd.service"});
  EXPECT_EQ(ok.code, 0) << ok.out << ok.err;
  // It checks the root's ExecStart: without the binary it fails.
  fs::remove(root.path() / "usr/bin/alignd");
  const RunResult bad =
      run({"/usr/bin/systemd-analyze", "verify", "--man=no", "--root=" + root.path().string(),
           "/usr/lib/systemd/system/alignd.service"});
  EXPECT_NE(bad.code, 0) << bad.out << bad.err;
}

// The replay decoder module ships in <libdir>/alignd/, and the installed alignd
// finds it there (relative to its own directory): a PNG flight replays; with the
// module removed the same replay is refused naming the path it looked at.
TEST_F(Package, InstalledAligndLoadsItsReplayDecoderFromTheInstalledPath) {
  const RunResult list = run({"/usr/bin/dpkg-deb", "-c", deb_});
  ASSERT_EQ(list.code, 0) << list.err;
  std::string modulePath;
  std::istringstream lines(list.out);
  for (std::string line; std::getline(lines, line);) {
    const auto at = line.find("./usr/lib/");
    if (at != std::string::npos && line.size() > at &&
        line.ends_with("/alignd/alignd-replay-decode.so")) {
      modulePath = line.substr(at + 1);  // "/usr/lib/<multiarch>/alignd/..."
    }
  }
  ASSERT_FALSE(modulePath.empty()) << "no alignd/alignd-replay-decode.so under /usr/lib:\n"
                                   << list.out;

  TempDir root("alignd-pkgroot");
  ASSERT_EQ(run({"/usr/bin/dpkg-deb", "-x", deb_, root.path().string()}).code, 0);
  const fs::path flight =
      test::cachedFlight({"--frames", "3", "--altitude", "80", "--width", "160", "--height", "128",
                          "--supersample", "1", "--seed", "2", "--format", "png"});
  auto replay = [&](const fs::path& out) {
    return run({(root.path() / "usr/bin/alignd").string(), "replay", "--calibration",
                (flight / "calibration.yml").string(), "--camera", (flight / "cam0").string(),
                "--camera", (flight / "cam1").string(), "--out", out.string(), "--altitude", "80",
                "--fast"});
  };
  TempDir out("alignd-pkgout");
  const RunResult ok = replay(out.path() / "a");
  EXPECT_EQ(ok.code, 0) << ok.out << ok.err;
  EXPECT_NE(ok.out.find("sets: 3 paired"), std::string::npos) << ok.out;

  const fs::path installed = root.path() / modulePath.substr(1);
  ASSERT_TRUE(fs::remove(installed)) << installed;
  const RunResult missing = replay(out.path() / "b");
  EXPECT_EQ(missing.code, 2) << missing.out << missing.err;
  EXPECT_NE(missing.err.find(installed.lexically_normal().string()), std::string::npos)
      << missing.err;
}

}  // namespace
}  // namespace alignd
