#include "daemon/faults/fault_injection.h"

#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <memory>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include <opencv2/core.hpp>

#include "daemon/core/frame_pool.h"
#include "daemon/storage/session_writer.h"

namespace alignd {
namespace {

namespace fs = std::filesystem;

std::string readAll(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

// Every file of a session by its path relative to the session directory.
std::vector<std::pair<std::string, std::string>> filesOf(const fs::path& dir) {
  std::vector<std::pair<std::string, std::string>> out;
  for (const auto& e : fs::recursive_directory_iterator(dir)) {
    if (e.is_regular_file()) out.emplace_back(fs::relative(e.path(), dir), readAll(e.path()));
  }
  std::sort(out.begin(), out.end());
  return out;
}

class FaultInjectionTest : public ::testing::Test {
 protected:
  void SetUp() override {
    root_ = fs::temp_directory_path() / ("alignd-faults-" + std::to_string(::getpid()));
    fs::remove_all(root_);
    fs::create_directories(root_);
    for (int c = 0; c < 2; ++c) {
      Frame* f = pool_.tryAcquire();
      ASSERT_NE(f, nullptr);
      cv::randu(f->image, 0, 255);
      f->info.camera = c;
      f->info.timestampNs = 1'700'000'000'000'000'000 + c;
      item_.aligned.frames[static_cast<std::size_t>(c)] = f;
    }
    item_.aligned.cameras = 2;
    item_.aligned.seq = 7;
    item_.record.disparityPx = 12.5;
    item_.record.alignNs = 3'000'000;
  }
  void TearDown() override { fs::remove_all(root_); }

  std::unique_ptr<SessionWriter> open(const std::string& name) {
    StorageOptions o;
    o.root = root_ / name;
    o.minFreeBytes = 0;
    auto w = SessionWriter::open(o);
    EXPECT_TRUE(w) << w.message();
    return std::move(w).value();
  }

  fs::path root_;
  FramePool pool_{2, cv::Size(64, 48), CV_8UC1};
  SetItem item_;
};

TEST_F(FaultInjectionTest, NoFaultIsTheWriterItself) {
  auto session = open("plain");
  SetWriter* const raw = session.get();
  const FaultInjection none;
  EXPECT_FALSE(none.any());
  EXPECT_EQ(withFaults(none, std::move(session)).get(), raw);
}

TEST_F(FaultInjectionTest, ADelayedWriteStoresWhatTheWriterStoresNoEarlierThanTheDelay) {
  auto direct = open("direct");
  const fs::path directDir = direct->sessionDir();
  ASSERT_TRUE(direct->write(item_));
  ASSERT_TRUE(direct->close());

  FaultInjection faults;
  faults.writeDelayMs = 40;
  ASSERT_TRUE(faults.any());
  auto delayedSession = open("delayed");
  const fs::path delayedDir = delayedSession->sessionDir();
  SessionWriter& session = *delayedSession;
  auto delayed = withFaults(faults, std::move(delayedSession));
  EXPECT_NE(delayed.get(), static_cast<SetWriter*>(&session));
  const auto t0 = std::chrono::steady_clock::now();
  ASSERT_TRUE(delayed->write(item_));
  const auto waited = std::chrono::steady_clock::now() - t0;
  EXPECT_GE(waited, std::chrono::milliseconds(40));
  EXPECT_EQ(session.counters().setsWritten, 1u);
  ASSERT_TRUE(session.close());

  const auto a = filesOf(directDir);
  const auto b = filesOf(delayedDir);
  ASSERT_FALSE(a.empty());
  EXPECT_EQ(a, b) << "the decorator changed what was stored";
}

TEST_F(FaultInjectionTest, TheInnerWritersErrorIsReturnedAsItIs) {
  auto session = open("closed");
  SessionWriter& inner = *session;
  ASSERT_TRUE(inner.close());
  const Status direct = inner.write(item_);
  ASSERT_FALSE(direct);
  FaultInjection faults;
  faults.writeDelayMs = 1;
  auto delayed = withFaults(faults, std::move(session));
  const Status viaDelay = delayed->write(item_);
  ASSERT_FALSE(viaDelay);
  EXPECT_EQ(viaDelay.message(), direct.message());
}

}  // namespace
}  // namespace alignd
