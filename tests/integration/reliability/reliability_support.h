#pragma once

// Shared checks of the reliability tests: a session on disk is consistent
// (every row of its index names complete frame files, no temporary file is
// named), and a byte snapshot of a directory tree to prove it was not touched.

#include <gtest/gtest.h>

#include <filesystem>
#include <map>
#include <opencv2/imgcodecs.hpp>
#include <set>
#include <string>

#include "daemon/storage/session_writer.h"
#include "tests/support/process.h"

namespace alignd::test {

inline bool isTemporaryName(const std::string& name) {
  return !name.empty() && (name.front() == '.' || name.find(".tmp") != std::string::npos);
}

// Path (relative to `dir`) -> bytes of every regular file under it.
inline std::map<std::string, std::string> snapshot(const std::filesystem::path& dir) {
  std::map<std::string, std::string> files;
  for (const auto& e : std::filesystem::recursive_directory_iterator(dir)) {
    if (!e.is_regular_file()) continue;
    files[std::filesystem::relative(e.path(), dir).string()] = readFile(e.path());
  }
  return files;
}

// The session directories under an output root.
inline std::set<std::filesystem::path> sessions(const std::filesystem::path& root) {
  std::set<std::filesystem::path> out;
  std::error_code ec;
  for (const auto& e : std::filesystem::directory_iterator(root, ec)) {
    if (e.is_directory()) out.insert(e.path());
  }
  return out;
}

struct SessionCheck {
  std::size_t rows = 0;       // complete rows of the index
  std::size_t unnamed = 0;    // complete frame files under a final name the index does not name
  std::size_t temporary = 0;  // temporary files left behind
};

// Every row of the index names existing files that decode to width x height,
// every complete line of index.csv is a row (only a torn last line is
// ignored), no named file has a temporary name, and every file under a final
// name in a camera directory decodes fully too. Adds failures to the test.
inline SessionCheck checkSession(const std::filesystem::path& session, int width, int height) {
  namespace fs = std::filesystem;
  SessionCheck check;
  const fs::path index = session / "index.csv";
  std::set<std::string> named;
  if (fs::exists(index)) {
    auto rows = readIndex(index);
    EXPECT_TRUE(rows) << session << ": " << rows.message();
    if (!rows) return check;
    check.rows = rows->size();
    // Complete lines (ending in '\n') minus the header = rows read.
    const std::string text = readFile(index);
    std::size_t lines = 0;
    for (char c : text) lines += c == '\n' ? 1 : 0;
    EXPECT_EQ(lines == 0 ? 0 : lines - 1, rows->size())
        << index << ": a complete line was not read as a row";
    for (const IndexRow& row : rows.value()) {
      EXPECT_EQ(row.files.size(), 2u) << index << " row " << row.seq;
      for (const std::string& file : row.files) {
        named.insert(file);
        EXPECT_FALSE(isTemporaryName(fs::path(file).filename().string()))
            << index << " names a temporary file " << file;
        const cv::Mat img = cv::imread((session / file).string(), cv::IMREAD_UNCHANGED);
        EXPECT_FALSE(img.empty()) << session / file << " named by the index does not decode";
        if (img.empty()) continue;
        EXPECT_EQ(img.cols, width) << file;
        EXPECT_EQ(img.rows, height) << file;
      }
    }
  }
  std::error_code ec;
  for (const auto& e : fs::recursive_directory_iterator(session, ec)) {
    if (!e.is_regular_file()) continue;
    const std::string name = e.path().filename().string();
    if (isTemporaryName(name)) {
      ++check.temporary;
      continue;
    }
    const std::string rel = fs::relative(e.path(), session).string();
    if (e.path().parent_path().filename().string().rfind("cam", 0) != 0) continue;
    if (named.count(rel) == 0) ++check.unnamed;
    const cv::Mat img = cv::imread(e.path().string(), cv::IMREAD_UNCHANGED);
    EXPECT_FALSE(img.empty()) << e.path() << " is under a final name but does not decode";
    if (!img.empty()) {
      EXPECT_EQ(img.cols, width) << e.path();
      EXPECT_EQ(img.rows, height) << e.path();
    }
  }
  return check;
}

}  // namespace alignd::test
