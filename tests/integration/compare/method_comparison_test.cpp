// The method comparison on a small version of the benchmark dataset (640x512,
// 2 flat pairs per altitude, a 100-frame climbing flight over flat ground): the
// real tools/method-comparison script renders it with alignd-simulate and
// runs alignd-compare, alignd replay --disparity auto and alignd-eval. This
// test reads their CSV output and checks the end-point-error claims, which do
// not depend on the machine; the timing claims are the script's own (it
// prints them) and are not judged here. No pairs over trees: only the SSIM
// claims (not judged here) use them, and each costs a render.

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include "tests/support/paths.h"
#include "tests/support/process.h"

namespace alignd {
namespace {

namespace fs = std::filesystem;

// A CSV file with a header line, as rows of name -> text.
std::vector<std::map<std::string, std::string>> readCsv(const fs::path& path) {
  std::vector<std::map<std::string, std::string>> rows;
  std::ifstream in(path);
  std::string line;
  if (!std::getline(in, line)) return rows;
  std::vector<std::string> header;
  {
    std::stringstream ss(line);
    for (std::string f; std::getline(ss, f, ',');) header.push_back(f);
  }
  while (std::getline(in, line)) {
    std::stringstream ss(line);
    std::map<std::string, std::string> row;
    std::size_t i = 0;
    for (std::string f; i < header.size() && std::getline(ss, f, ','); ++i) row[header[i]] = f;
    rows.push_back(row);
  }
  return rows;
}

double number(const std::map<std::string, std::string>& row, const std::string& key) {
  const auto it = row.find(key);
  if (it == row.end() || it->second.empty()) return std::nan("");
  return std::strtod(it->second.c_str(), nullptr);
}

// One statistic of summary.csv (group,method,quantity,n,min,max,mean,median,sd).
double summaryValue(const fs::path& file, const std::string& group, const std::string& method,
                    const std::string& quantity, const std::string& column) {
  for (const auto& row : readCsv(file)) {
    if (row.at("group") == group && row.at("method") == method && row.at("quantity") == quantity) {
      return number(row, column);
    }
  }
  return std::nan("");
}

// The number of leading sets (1-based index of the last one) whose mean EPE
// is above limitPx: every set after it is within the limit.
int settledAfter(const std::vector<double>& epe, double limitPx) {
  int last = 0;
  for (std::size_t i = 0; i < epe.size(); ++i) {
    if (!(epe[i] <= limitPx)) last = static_cast<int>(i) + 1;
  }
  return last;
}

std::vector<double> replayEpe(const fs::path& dir) {
  std::vector<double> epe;
  for (const auto& row : readCsv(dir / "eval.csv")) epe.push_back(number(row, "epe_mean_px"));
  return epe;
}

// One test (the dataset is rendered once; ctest runs each TEST on its own).
TEST(MethodComparison, EndPointErrorClaimsHoldOnASmallBenchmark) {
  test::TempDir dir("alignd-method-comparison");
  const test::RunResult r =
      test::run({ALIGND_METHOD_COMPARISON, "--build-dir", ALIGND_BINARY_DIR, "--out",
                 dir.path().string(), "--width", "640", "--height", "512", "--per-altitude", "2",
                 "--tree-pairs", "0", "--climb-frames", "100", "--climb-trees", "0", "--skip-ecc"},
                std::chrono::minutes(18));
  // 0: every claim held; 1: a claim failed (the timing and SSIM ones are not
  // this test's to judge); anything else: the script did not finish.
  ASSERT_TRUE(r.code == 0 || r.code == 1) << "exit " << r.code << "\n" << r.out << r.err;
  const fs::path results = dir.path() / "results";
  ASSERT_TRUE(fs::exists(results / "checks.txt")) << r.out << r.err;

  {
    SCOPED_TRACE("tracked disparity on flat pairs at every altitude");
    const fs::path summary = results / "pairs" / "summary.csv";
    for (const char* altitude : {"60", "80", "120"}) {
      const std::string group = std::string(altitude) + "m-flat";
      EXPECT_EQ(summaryValue(summary, group, "tracked", "epe_mean_px", "n"), 2.0) << group;
      EXPECT_LT(summaryValue(summary, group, "tracked", "epe_mean_px", "median"), 0.1) << group;
      // The disparity from the true altitude is as good (the rig's geometry is right).
      EXPECT_LT(summaryValue(summary, group, "altitude", "epe_mean_px", "median"), 0.1) << group;
    }
    // The fixed disparity is the first pair's (60 m): right there, wrong above.
    EXPECT_LT(summaryValue(summary, "60m-flat", "fixed", "epe_mean_px", "median"), 0.1);
    EXPECT_GT(summaryValue(summary, "80m-flat", "fixed", "epe_mean_px", "median"), 3.0);
    EXPECT_GT(summaryValue(summary, "120m-flat", "fixed", "epe_mean_px", "median"), 8.0);
  }
  {
    // Over flat ground every overlap pixel is ground both cameras see (the
    // scenes from scenes.csv): the ground SSIM is the overlap's.
    SCOPED_TRACE("SSIM over the ground pixels of flat pairs");
    int scored = 0;
    for (const auto& row : readCsv(results / "pairs" / "pairs.csv")) {
      const std::string m = row.at("method");
      if (m != "tracked" && m != "lk" && m != "published") continue;
      EXPECT_NEAR(number(row, "ground_fraction"), 1.0, 1e-9) << m << " " << row.at("frame");
      EXPECT_NEAR(number(row, "ssim_ground"), number(row, "ssim_overlap"), 1e-9)
          << m << " " << row.at("frame");
      ++scored;
    }
    EXPECT_EQ(scored, 18);
  }
  {
    SCOPED_TRACE("the tracker follows the climb in alignd-compare");
    std::vector<double> tracked, fixed;
    for (const auto& row : readCsv(results / "climb" / "pairs.csv")) {
      if (row.at("method") == "tracked") tracked.push_back(number(row, "epe_mean_px"));
      if (row.at("method") == "fixed") fixed.push_back(number(row, "epe_mean_px"));
    }
    ASSERT_EQ(tracked.size(), 100u);
    // A constant disparity is far off during the climb ...
    EXPECT_GT(*std::max_element(fixed.begin(), fixed.end()), 5.0);
    // ... the tracker (started 10 % off) is within 1 px from its 10th set on.
    EXPECT_LE(settledAfter(tracked, 1.0), 10);
  }
  {
    SCOPED_TRACE("alignd replay --disparity auto, measuring every set");
    const std::vector<double> epe = replayEpe(results / "replay-every1");
    ASSERT_EQ(epe.size(), 100u);
    EXPECT_LE(settledAfter(epe, 1.0), 10);
  }
  {
    // Maps held for two sets while the ground moves up to 4 px/s: a looser
    // bound than measuring every set (see docs/method-comparison.md).
    SCOPED_TRACE("alignd replay --disparity auto, measuring every other set");
    const std::vector<double> epe = replayEpe(results / "replay-every2");
    ASSERT_EQ(epe.size(), 100u);
    EXPECT_LE(settledAfter(epe, 2.0), 10);
  }
}

}  // namespace
}  // namespace alignd
