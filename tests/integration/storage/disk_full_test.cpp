// The session writer filling a real 8 MiB tmpfs: storage_full, no partial file,
// an index consistent with the files, and writing resumed once space is freed.
#include <sys/mount.h>
#include <sys/statvfs.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <ostream>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "daemon/core/frame_pool.h"
#include "daemon/storage/session_writer.h"
#include "tests/support/private_mounts.h"

namespace alignd {
namespace {

namespace fs = std::filesystem;

// Before main, while the process has one thread: a mount namespace (and a user
// namespace where mounting is not permitted), so that the tmpfs mounts as any
// user.
const std::string kPrivateMounts = test::enterPrivateMounts();

constexpr int kCameras = 2;
const cv::Size kSize(256, 256);  // 128 KiB per 16-bit frame, 256 KiB per set

struct Case {
  const char* name;
  ImageFormat format;
  TiffCodec codec;
  FsyncPolicy fsync;
};

void PrintTo(const Case& c, std::ostream* os) {
  *os << c.name;
}

class DiskFull : public ::testing::TestWithParam<Case> {
 protected:
  void SetUp() override {
    std::string tmpl = (fs::temp_directory_path() / "alignd_diskfull_XXXXXX").string();
    ASSERT_NE(mkdtemp(tmpl.data()), nullptr);
    base_ = tmpl;
    mnt_ = base_ / "mnt";
    fs::create_directories(mnt_);
    if (::mount("tmpfs", mnt_.c_str(), "tmpfs", 0, "size=8m,mode=0755") != 0) {
      const int err = errno;
      FAIL() << "cannot mount an 8 MiB tmpfs on " << mnt_ << ": " << std::strerror(err)
             << (kPrivateMounts.empty() ? "" : " (" + kPrivateMounts + ")");
    }
    mounted_ = true;
  }
  void TearDown() override {
    if (mounted_) ::umount2(mnt_.c_str(), MNT_DETACH);
    std::error_code ec;
    fs::remove_all(base_, ec);
  }

  // A file of real bytes that takes `bytes` of the tmpfs until it is removed.
  void writeBallast(std::size_t bytes) {
    std::ofstream out(mnt_ / "ballast", std::ios::binary);
    const std::string block(64 * 1024, 'b');
    for (std::size_t n = 0; n < bytes; n += block.size()) {
      out.write(block.data(), static_cast<std::streamsize>(std::min(block.size(), bytes - n)));
    }
    out.close();
    ASSERT_TRUE(out.good()) << "ballast";
  }

  static std::uint64_t freeBytes(const fs::path& p) {
    struct statvfs st {};
    EXPECT_EQ(::statvfs(p.c_str(), &st), 0);
    return static_cast<std::uint64_t>(st.f_bavail) * st.f_frsize;
  }

  StorageOptions options() const {
    StorageOptions o;
    o.root = mnt_ / "sessions";
    o.cameras = kCameras;
    o.format = GetParam().format;
    o.tiffCodec = GetParam().codec;
    o.fsync = GetParam().fsync;
    o.fsyncIntervalMs = 0;
    o.minFreeBytes = 0;
    o.freeCheckIntervalMs = 0;
    return o;
  }

  // Writes set `seq` (noise: nothing compresses it away); remembers its images
  // when it was stored.
  Status writeSet(SessionWriter& w, FramePool& pool, std::uint64_t seq) {
    FrameSet set;
    set.seq = seq;
    set.cameras = kCameras;
    set.disparityPx = 10.5;
    std::vector<cv::Mat> images;
    for (int i = 0; i < kCameras; ++i) {
      Frame* f = pool.tryAcquire();
      EXPECT_NE(f, nullptr);
      cv::RNG rng(seq * 31 + static_cast<std::uint64_t>(i));
      rng.fill(f->image, cv::RNG::UNIFORM, 0, 65536);
      f->info.timestampNs = static_cast<std::int64_t>(seq) * 200'000'000 + i;
      set.frames[static_cast<std::size_t>(i)] = f;
      images.push_back(f->image.clone());
    }
    Status s = w.write(set);
    if (s) stored_[seq] = images;
    for (int i = 0; i < kCameras; ++i) pool.release(set.frames[static_cast<std::size_t>(i)]);
    return s;
  }

  // The session as a reader after a crash would see it: every row's files exist
  // and decode to the very frame written, every frame file is named by a row,
  // no temporary is left, and the rows are exactly the sets stored.
  void expectConsistent(const SessionWriter& w) {
    const fs::path session = w.sessionDir();
    auto rows = readIndex(session / "index.csv");
    ASSERT_TRUE(rows.isOk()) << rows.message();
    ASSERT_EQ(rows->size(), stored_.size());
    ASSERT_EQ(rows->size(), w.counters().setsWritten);
    std::size_t named = 0;
    for (const IndexRow& row : rows.value()) {
      ASSERT_EQ(stored_.count(row.seq), 1u) << "row for a set that was not stored: " << row.seq;
      ASSERT_EQ(row.files.size(), static_cast<std::size_t>(kCameras));
      for (int i = 0; i < kCameras; ++i) {
        const fs::path f = session / row.files[static_cast<std::size_t>(i)];
        const cv::Mat back = cv::imread(f.string(), cv::IMREAD_UNCHANGED);
        ASSERT_FALSE(back.empty()) << f;
        ASSERT_EQ(back.size(), kSize) << f;
        EXPECT_EQ(cv::norm(back, stored_[row.seq][static_cast<std::size_t>(i)], cv::NORM_INF), 0.0)
            << f;
        ++named;
      }
    }
    std::size_t frames = 0;
    for (const auto& e : fs::recursive_directory_iterator(session)) {
      const std::string n = e.path().filename().string();
      EXPECT_FALSE(n.front() == '.' || n.ends_with(".tmp")) << "temporary left: " << e.path();
      if (e.is_regular_file() && e.path().parent_path().filename().string().starts_with("cam")) {
        ++frames;
      }
    }
    EXPECT_EQ(frames, named) << "frame files on disk that the index does not name";
  }

  fs::path base_, mnt_;
  bool mounted_ = false;
  std::map<std::uint64_t, std::vector<cv::Mat>> stored_;
};

TEST_P(DiskFull, FillsTheFilesystemThenResumesWhenSpaceIsFreed) {
  writeBallast(2u << 20);
  FramePool pool(kCameras, kSize, CV_16UC1);
  auto opened = SessionWriter::open(options());
  ASSERT_TRUE(opened.isOk()) << opened.message();
  SessionWriter& w = *opened.value();

  std::uint64_t seq = 0;
  Status first = Status::ok();
  for (; seq < 100 && w.state() == StorageState::kWriting; ++seq) first = writeSet(w, pool, seq);
  ASSERT_EQ(w.state(), StorageState::kFull) << "100 sets of 256 KiB fitted in 8 MiB";
  EXPECT_FALSE(first.isOk());
  EXPECT_NE(first.message().find("ENOSPC"), std::string::npos) << first.message();
  EXPECT_NE(w.lastError().find("ENOSPC"), std::string::npos) << w.lastError();
  EXPECT_GE(stored_.size(), 10u) << "about 22 sets fit in the 6 MiB left";
  EXPECT_EQ(w.counters().fullEvents, 1u);
  EXPECT_EQ(w.counters().writeErrors, 1u);
  EXPECT_EQ(w.counters().setsNotStored, 1u);
  expectConsistent(w);

  // Still full: sets keep coming and are counted, the disk is not retried.
  for (int k = 0; k < 5; ++k, ++seq) EXPECT_FALSE(writeSet(w, pool, seq).isOk());
  EXPECT_EQ(w.state(), StorageState::kFull);
  EXPECT_EQ(w.counters().setsNotStored, 6u);
  EXPECT_EQ(w.counters().writeErrors, 1u);
  expectConsistent(w);

  // Space comes back: the next set is stored without anyone telling the writer.
  const std::uint64_t storedBefore = w.counters().setsWritten;
  fs::remove(mnt_ / "ballast");
  for (int k = 0; k < 4; ++k, ++seq) {
    const Status s = writeSet(w, pool, seq);
    EXPECT_TRUE(s.isOk()) << s.message();
  }
  EXPECT_EQ(w.state(), StorageState::kWriting);
  EXPECT_EQ(w.counters().setsWritten, storedBefore + 4);
  EXPECT_EQ(w.counters().setsNotStored, 6u);
  expectConsistent(w);

  // And fills up again: a second storage_full, just as clean.
  for (int k = 0; k < 100 && w.state() == StorageState::kWriting; ++k, ++seq) {
    (void)writeSet(w, pool, seq);
  }
  EXPECT_EQ(w.state(), StorageState::kFull);
  EXPECT_EQ(w.counters().fullEvents, 2u);
  expectConsistent(w);
  EXPECT_TRUE(w.close().isOk()) << w.lastError();
}

TEST_P(DiskFull, MinimumFreeSpaceStopsWritingBeforeTheFilesystemIsFull) {
  writeBallast(1u << 20);
  FramePool pool(kCameras, kSize, CV_16UC1);
  StorageOptions o = options();
  o.minFreeBytes = 3u << 20;
  auto opened = SessionWriter::open(o);
  ASSERT_TRUE(opened.isOk()) << opened.message();
  SessionWriter& w = *opened.value();

  std::uint64_t seq = 0;
  for (; seq < 100 && w.state() == StorageState::kWriting; ++seq) (void)writeSet(w, pool, seq);
  ASSERT_EQ(w.state(), StorageState::kFull);
  EXPECT_EQ(w.counters().writeErrors, 0u)
      << "the filesystem itself never ran out: " << w.lastError();
  EXPECT_NE(w.lastError().find("storage.min_free_mb"), std::string::npos) << w.lastError();
  EXPECT_GE(freeBytes(mnt_), o.minFreeBytes) << "written below the minimum";
  EXPECT_LT(freeBytes(mnt_), o.minFreeBytes + (3u << 19)) << "stopped far too early";
  EXPECT_GE(stored_.size(), 10u);
  expectConsistent(w);

  fs::remove(mnt_ / "ballast");
  const Status s = writeSet(w, pool, seq++);
  EXPECT_TRUE(s.isOk()) << s.message();
  EXPECT_EQ(w.state(), StorageState::kWriting);
  expectConsistent(w);
  EXPECT_TRUE(w.close().isOk()) << w.lastError();
}

TEST_P(DiskFull, WhileFullFreeSpaceIsOnlyCheckedOncePerInterval) {
  writeBallast(2u << 20);
  FramePool pool(kCameras, kSize, CV_16UC1);
  StorageOptions o = options();
  o.freeCheckIntervalMs = 3'600'000;  // not within this test
  auto opened = SessionWriter::open(o);
  ASSERT_TRUE(opened.isOk()) << opened.message();
  SessionWriter& w = *opened.value();
  std::uint64_t seq = 0;
  for (; seq < 100 && w.state() == StorageState::kWriting; ++seq) (void)writeSet(w, pool, seq);
  ASSERT_EQ(w.state(), StorageState::kFull);
  fs::remove(mnt_ / "ballast");
  for (int k = 0; k < 5; ++k, ++seq) EXPECT_FALSE(writeSet(w, pool, seq).isOk());
  EXPECT_EQ(w.state(), StorageState::kFull) << "resumed without a due free-space check";
  EXPECT_EQ(w.counters().freeSpaceChecks, 1u) << "statvfs() per set";
  expectConsistent(w);
}

TEST_P(DiskFull, ASecondCameraThatDoesNotFitTakesTheFirstCamerasFileWithIt) {
  FramePool pool(kCameras, kSize, CV_16UC1);
  auto opened = SessionWriter::open(options());
  ASSERT_TRUE(opened.isOk()) << opened.message();
  SessionWriter& w = *opened.value();
  // Leave room for one frame and a half (a frame takes 33 or 34 pages of 4 KiB).
  writeBallast(freeBytes(mnt_) - 50 * 4096);
  const Status s = writeSet(w, pool, 0);
  ASSERT_FALSE(s.isOk());
  EXPECT_NE(s.message().find("cam1"), std::string::npos) << s.message();
  EXPECT_NE(s.message().find("ENOSPC"), std::string::npos) << s.message();
  EXPECT_TRUE(fs::is_empty(w.sessionDir() / "cam0")) << "camera 0's file of the failed set stayed";
  EXPECT_TRUE(fs::is_empty(w.sessionDir() / "cam1"));
  EXPECT_EQ(w.state(), StorageState::kFull);
  expectConsistent(w);

  fs::remove(mnt_ / "ballast");
  const Status again = writeSet(w, pool, 1);
  EXPECT_TRUE(again.isOk()) << again.message();
  expectConsistent(w);
}

INSTANTIATE_TEST_SUITE_P(
    Formats, DiskFull,
    ::testing::Values(Case{"pgm_index", ImageFormat::kPgm, TiffCodec::kNone, FsyncPolicy::kIndex},
                      Case{"tiffzstd_everyframe", ImageFormat::kTiff, TiffCodec::kZstd,
                           FsyncPolicy::kEveryFrame},
                      Case{"png_none", ImageFormat::kPng, TiffCodec::kNone, FsyncPolicy::kNone}),
    [](const auto& p) { return std::string(p.param.name); });

}  // namespace
}  // namespace alignd
