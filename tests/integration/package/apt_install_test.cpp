// The Debian package installed the way a payload engineer installs it:
// `apt-get install ./alignd_<version>_<arch>.deb` in a fresh Debian 12 root
// (mmdebstrap --variant=apt: apt and nothing else, none of alignd's libraries;
// Recommends other than systemd left out), so apt must find every library the
// binaries need through the package's Depends; then `alignd --version` runs in that root, every
// packaged binary has all its libraries, postinst has made the user, and `systemd-analyze verify`
// accepts the installed unit. Then, in the same root (one root install for both cases: making it
// is the long part), alignd and that library are purged and the same package with the library
// dropped from Depends is installed by apt: the binaries must then miss it, which shows the check
// can fail. Needs root (chroot, mount namespace) and Debian's archive; skips naming the reason
// otherwise. The base root and the downloaded packages are kept in the build directory, so a
// rerun downloads nothing but the package lists.
#include <unistd.h>

#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <string>

#include "tests/support/process.h"

namespace alignd {
namespace {

namespace fs = std::filesystem;
using test::run;
using test::RunResult;
using test::TempDir;

const char* const kBinaries[] = {"alignd",      "alignctl",         "alignd-simulate",
                                 "alignd-eval", "alignd-calibrate", "alignd-compare"};

RunResult sh(const std::string& script, std::chrono::minutes timeout = std::chrono::minutes(10)) {
  return run({"/bin/sh", "-c", script}, timeout);
}

std::string quote(const fs::path& p) {
  return "'" + p.string() + "'";
}

// Runs `command` in the root with /proc mounted, in a mount namespace of its own.
RunResult inRoot(const fs::path& root, const std::string& command) {
  return run({"/usr/bin/unshare", "--mount", "--fork", "/bin/sh", "-c",
              "mount -t proc proc \"$0/proc\" && exec chroot \"$0\" /bin/sh -c \"$1\"",
              root.string(), "export DEBIAN_FRONTEND=noninteractive LC_ALL=C.UTF-8; " + command},
             std::chrono::minutes(10));
}

class AptInstall : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    if (std::string(ALIGND_TEST_PREFIX) != "/usr") {
      skip_ = "this build directory has CMAKE_INSTALL_PREFIX=" ALIGND_TEST_PREFIX
              " (the package needs /usr)";
      return;
    }
    if (geteuid() != 0) {
      skip_ = "not root: chroot and the mount namespace need root";
      return;
    }
    for (const char* tool : {"mmdebstrap", "dpkg-deb", "unshare", "systemd-analyze"}) {
      if (sh(std::string("command -v ") + tool + " >/dev/null").code != 0) {
        skip_ = std::string(tool) + " missing (tools/install-deps test)";
        return;
      }
    }
    out_ = new TempDir("alignd-aptdeb");
    const RunResult r = run(
        {ALIGND_TEST_CPACK, "-G", "DEB", "--config",
         std::string(ALIGND_TEST_BUILD_DIR) + "/CPackConfig.cmake", "-B", out_->path().string()},
        std::chrono::minutes(8));
    ASSERT_EQ(r.code, 0) << r.out << r.err;
    for (const auto& e : fs::directory_iterator(out_->path())) {
      if (e.path().extension() == ".deb") deb_ = e.path();
    }
    ASSERT_FALSE(deb_.empty()) << r.out;

    // A fresh Debian 12 with apt only, made once per build directory, or
    // once per ALIGND_TEST_PACKAGE_ROOT (tools/test: outside the tree, so
    // that a fresh clone does not make it again). Each test unpacks its own
    // root from it.
    const char* shared = std::getenv("ALIGND_TEST_PACKAGE_ROOT");
    cache_ = shared != nullptr && *shared != '\0'
                 ? fs::path(shared)
                 : fs::path(ALIGND_TEST_BUILD_DIR) / "package-root";
    fs::create_directories(cache_ / "archives");
    const fs::path base = cache_ / "bookworm-apt.tar";
    if (!fs::exists(base)) {
      const fs::path partial = cache_ / ("partial-" + std::to_string(::getpid()) + ".tar");
      const RunResult m = sh("mmdebstrap --quiet --mode=root --variant=apt --architectures=" +
                             std::string(ALIGND_TEST_DEB_ARCH) + " bookworm " + quote(partial) +
                             " " ALIGND_TEST_DEBIAN_MIRROR " 2>&1");
      if (m.code != 0) {
        skip_ = "cannot make a Debian 12 root (mmdebstrap: Debian's archive not reachable?): " +
                m.out.substr(m.out.size() > 300 ? m.out.size() - 300 : 0);
        return;
      }
      fs::rename(partial, base);  // atomic: a run beside this one sees all of it or none
    }
  }
  static void TearDownTestSuite() {
    delete out_;
    out_ = nullptr;
  }
  void SetUp() override {
    if (!skip_.empty()) GTEST_SKIP() << skip_;
    ASSERT_FALSE(deb_.empty());
  }

  // A fresh root from the cached base with `deb` installed by apt-get (and
  // systemd when asked). The downloaded packages go back to the cache.
  // Returns apt-get's result.
  static RunResult installInFreshRoot(const fs::path& root, const fs::path& deb, bool withSystemd) {
    const fs::path archives = root / "var/cache/apt/archives";
    RunResult x =
        sh("tar -xf " + quote(cache_ / "bookworm-apt.tar") + " -C " + quote(root) + " && cp " +
           quote(deb) + " " + quote(root / "tmp/alignd.deb") + " && cp -n " +
           quote(cache_ / "archives") + "/*.deb " + quote(archives) + "/ 2>/dev/null; true");
    if (x.code != 0) return x;
    const RunResult u = inRoot(root, "apt-get update -qq 2>&1");
    if (u.code != 0) {
      skip_ = "apt-get update in the root failed (Debian's archive not reachable?): " + u.out;
      return u;
    }
    // systemd (Recommends) for postinst's sysusers/tmpfiles, no other
    // Recommends (they add a few hundred packages and nothing alignd needs).
    const RunResult i = inRoot(root,
                               "apt-get install -y -q --no-install-recommends "
                               "-o Dpkg::Options::=--force-unsafe-io /tmp/alignd.deb " +
                                   std::string(withSystemd ? "systemd" : "") + " 2>&1");
    sh("cp -n " + quote(archives) + "/*.deb " + quote(cache_ / "archives") + "/ 2>/dev/null; true");
    return i;
  }

  // Libraries no package in the root provides, per packaged binary ("" if none).
  static std::string missingLibraries(const fs::path& root) {
    std::string missing;
    for (const char* b : kBinaries) {
      const RunResult l = inRoot(root, std::string("ldd /usr/bin/") + b + " 2>&1");
      if (l.code != 0 || l.out.find("not found") != std::string::npos) {
        missing += std::string(b) + ":\n" + l.out;
      }
    }
    return missing;
  }

  static inline TempDir* out_ = nullptr;
  static inline fs::path deb_;
  static inline fs::path cache_;
  static inline std::string skip_;
};

// One test for both cases: the missing-dependency case reuses the root of the
// first (ctest runs each TEST in a process of its own, so two tests would make
// two roots).
TEST_F(AptInstall, InAFreshDebianRootTheDaemonRunsAndWithoutADependencyItsLibraryIsMissing) {
  TempDir work("alignd-aptroot");
  const fs::path root = work / "root";
  fs::create_directories(root);
  const RunResult i = installInFreshRoot(root, deb_, true);
  if (!skip_.empty()) GTEST_SKIP() << skip_;
  ASSERT_EQ(i.code, 0) << i.out << i.err;

  {
    SCOPED_TRACE("the package as built, installed by apt-get with systemd");
    EXPECT_EQ(missingLibraries(root), "");
    const RunResult v = inRoot(root, "/usr/bin/alignd --version");
    ASSERT_EQ(v.code, 0) << v.out << v.err;
    EXPECT_EQ(v.out.rfind("alignd " ALIGND_TEST_VERSION " (git ", 0), 0u) << v.out;
    for (const char* lib : {"\nOpenCV ", "\nAravis ", "\nlibgpiod "}) {
      EXPECT_NE(v.out.find(lib), std::string::npos) << lib << " missing:\n" << v.out;
    }
    // postinst made the service user (systemd-sysusers).
    const RunResult user = inRoot(root, "getent passwd alignd");
    EXPECT_EQ(user.code, 0) << user.out << user.err;
    const RunResult status = inRoot(root, "dpkg-query -W -f='${Status}' alignd");
    EXPECT_EQ(status.out, "install ok installed");

    const RunResult ok = run({"/usr/bin/systemd-analyze", "verify", "--man=no",
                              "--root=" + root.string(), "/usr/lib/systemd/system/alignd.service"});
    EXPECT_EQ(ok.code, 0) << ok.out << ok.err;
  }

  {
    SCOPED_TRACE("the same package without libyaml-cpp0.7 in Depends");
    // libyaml-cpp0.7 is the config parser's; nothing else in Depends pulls it in.
    const fs::path tree = work / "tree";
    const fs::path bad = work / "alignd-bad.deb";
    const RunResult r =
        sh("dpkg-deb -R " + quote(deb_) + " " + quote(tree) +
           " && sed -i -E 's/, libyaml-cpp0\\.7 \\([^)]*\\)//' " + quote(tree / "DEBIAN/control") +
           " && ! grep -q libyaml-cpp " + quote(tree / "DEBIAN/control") +
           " && dpkg-deb -Zgzip -z1 -b " + quote(tree) + " " + quote(bad) + " >/dev/null && cp " +
           quote(bad) + " " + quote(root / "tmp/alignd-bad.deb"));
    ASSERT_EQ(r.code, 0) << r.out << r.err;
    // The root as apt left it, less alignd and the library (purged by apt-get,
    // which takes alignd with it as it depends on the library).
    const RunResult p = inRoot(root, "apt-get purge -y -q libyaml-cpp0.7 2>&1");
    ASSERT_EQ(p.code, 0) << p.out << p.err;
    ASSERT_NE(inRoot(root, "dpkg-query -W -f='${Status}' alignd").out, "install ok installed");
    ASSERT_NE(inRoot(root, "dpkg-query -W -f='${Status}' libyaml-cpp0.7").out,
              "install ok installed");
    const RunResult b = inRoot(root,
                               "apt-get install -y -q --no-install-recommends "
                               "-o Dpkg::Options::=--force-unsafe-io /tmp/alignd-bad.deb 2>&1");
    ASSERT_EQ(b.code, 0) << b.out << b.err;
    EXPECT_EQ(inRoot(root, "dpkg-query -W -f='${Status}' alignd").out, "install ok installed");
    EXPECT_NE(missingLibraries(root).find("libyaml-cpp.so.0.7 => not found"), std::string::npos);
    EXPECT_NE(inRoot(root, "/usr/bin/alignd --version").code, 0);
  }
}

}  // namespace
}  // namespace alignd
