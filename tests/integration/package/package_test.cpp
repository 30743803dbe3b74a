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

}  // namespace
}  // namespace alignd
