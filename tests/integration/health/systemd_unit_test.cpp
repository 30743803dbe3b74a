// systemd/alignd.service checked by the real systemd-analyze: `verify` (with
// ExecStart pointing at the built alignd, since the installed one need not
// exist here) and `security --offline=yes` (exposure 3.0 or better).
#include <cstdlib>
#include <fstream>
#include <regex>
#include <string>

#include <gtest/gtest.h>

#include "tests/integration/health/daemon_support.h"
#include "tests/support/paths.h"

namespace alignd {
namespace {

std::string systemdAnalyze() {
  for (const char* p : {"/usr/bin/systemd-analyze", "/bin/systemd-analyze"}) {
    if (access(p, X_OK) == 0) return p;
  }
  return "";
}

// The unit with ExecStart= on the built binary, in dir.
std::filesystem::path unitForTest(const std::filesystem::path& dir) {
  std::string text =
      test::slurp(std::filesystem::path(ALIGND_SOURCE_DIR) / "systemd/alignd.service");
  const std::string from = "ExecStart=/usr/bin/alignd";
  const auto at = text.find(from);
  if (at == std::string::npos) return {};
  text.replace(at, from.size(), "ExecStart=" + test::builtBinary("daemon/app/alignd").string());
  const auto path = dir / "alignd.service";
  std::ofstream(path) << text;
  return path;
}

TEST(SystemdUnitTest, VerifyPasses) {
  const std::string analyze = systemdAnalyze();
  if (analyze.empty()) GTEST_SKIP() << "systemd-analyze is not installed (package systemd)";
  test::SocketTempDir dir;
  const auto unit = unitForTest(dir.path());
  ASSERT_FALSE(unit.empty()) << "no ExecStart=/usr/bin/alignd in systemd/alignd.service";
  const auto r = test::run({analyze, "verify", unit.string()}, dir.path());
  EXPECT_EQ(r.code, 0) << r.out << r.err;
  EXPECT_EQ(r.err, "") << "verify warns";
}

TEST(SystemdUnitTest, SecurityExposureIsThreeOrBetter) {
  const std::string analyze = systemdAnalyze();
  if (analyze.empty()) GTEST_SKIP() << "systemd-analyze is not installed (package systemd)";
  test::SocketTempDir dir;
  const auto unit = unitForTest(dir.path());
  ASSERT_FALSE(unit.empty());
  const auto r =
      test::run({analyze, "security", "--offline=yes", "--no-pager", unit.string()}, dir.path());
  std::smatch m;
  const std::string all = r.out + r.err;
  ASSERT_TRUE(std::regex_search(all, m, std::regex(R"(Overall exposure level for \S+: ([0-9.]+))")))
      << all;
  const double exposure = std::stod(m[1].str());
  EXPECT_LE(exposure, 3.0) << all;
  RecordProperty("exposure", m[1].str());
}

TEST(SystemdUnitTest, SysusersAndTmpfilesEntriesNameTheUserAndTheStorage) {
  const std::filesystem::path src(ALIGND_SOURCE_DIR);
  const std::string sysusers = test::slurp(src / "systemd/alignd.sysusers");
  const std::string tmpfiles = test::slurp(src / "systemd/alignd.tmpfiles");
  const std::string unit = test::slurp(src / "systemd/alignd.service");
  EXPECT_TRUE(std::regex_search(sysusers, std::regex(R"((^|\n)u alignd )"))) << sysusers;
  EXPECT_TRUE(
      std::regex_search(tmpfiles, std::regex(R"((^|\n)d /var/lib/alignd 0750 alignd alignd)")))
      << tmpfiles;
  for (const char* line :
       {"Type=notify", "User=alignd", "RuntimeDirectory=alignd", "ReadWritePaths=/var/lib/alignd",
        "RestartPreventExitStatus=2", "Restart=on-failure"}) {
    EXPECT_NE(unit.find(std::string("\n") + line + "\n"), std::string::npos) << line;
  }
}

}  // namespace
}  // namespace alignd
