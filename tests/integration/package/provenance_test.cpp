// A replay session records how it was made: the real alignd binary writes
// provenance.json (versions, command line, calibration copy) into the session
// directory it creates.
#include <gtest/gtest.h>

#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>

#include "tests/support/process.h"

namespace alignd {
namespace {

namespace fs = std::filesystem;
using test::run;
using test::RunResult;
using test::TempDir;

TEST(Provenance, ReplaySessionHoldsVersionsCommandLineAndCalibration) {
  const fs::path f = test::cachedFlight({"--frames", "3", "--altitude", "80", "--width", "320",
                                         "--height", "256", "--noise", "1", "--seed", "5"});
  TempDir out("alignd-provenance");
  const std::vector<std::string> argv = {test::alignd(),  "replay",
                                         "--calibration", (f / "calibration.yml").string(),
                                         "--camera",      (f / "cam0").string(),
                                         "--camera",      (f / "cam1").string(),
                                         "--out",         out.path().string(),
                                         "--altitude",    "80",
                                         "--fast"};
  const RunResult r = run(argv);
  ASSERT_EQ(r.code, 0) << r.out << r.err;
  const fs::path session = test::sessionFromOutput(r.out);
  ASSERT_FALSE(session.empty()) << r.out;
  const fs::path file = session / "provenance.json";
  ASSERT_TRUE(fs::is_regular_file(file)) << file;
  EXPECT_FALSE(fs::exists(session / "provenance.json.tmp"));
  const nlohmann::json j = nlohmann::json::parse(test::readFile(file));

  const RunResult v = run({test::alignd(), "--version"});
  ASSERT_EQ(v.code, 0);
  const auto& ver = j.at("versions");
  EXPECT_EQ(v.out.rfind("alignd " + ver.at("alignd").get<std::string>() + " (git " +
                            ver.at("git_revision").get<std::string>() + ", " +
                            ver.at("build_type").get<std::string>() + " build)",
                        0),
            0u)
      << v.out << j.dump(2);
  for (const char* k : {"opencv", "aravis", "libgpiod"}) {
    EXPECT_NE(v.out.find(ver.at(k).get<std::string>()), std::string::npos) << k;
  }
  EXPECT_EQ(j.at("command_line").get<std::vector<std::string>>(), argv);
  EXPECT_TRUE(j.at("config").is_null());
  ASSERT_EQ(j.at("calibration").size(), 1u);
  const fs::path copy = session / j.at("calibration")[0].at("copy").get<std::string>();
  EXPECT_EQ(test::readFile(copy), test::readFile(f / "calibration.yml"));
}

}  // namespace
}  // namespace alignd
