#include "daemon/storage/session_writer.h"

#include <dlfcn.h>
#include <sys/mount.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <memory>
#include <mutex>
#include <ostream>
#include <set>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <tiffio.h>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "daemon/core/frame_pool.h"
#include "tests/support/private_mounts.h"

// The flushes this process asks the kernel for, seen from outside the writer:
// fsync, fdatasync and syncfs are defined here, in the test executable, so the
// writer's calls (a static library linked in) come here first; each call is
// recorded with the path of its descriptor, then passed to the C library.
namespace {
std::mutex syncMutex;
std::vector<std::string> syncCalls;  // "call path"
bool recordSyncs = false;

int recordSync(const char* call, int fd) {
  std::lock_guard<std::mutex> lock(syncMutex);
  if (recordSyncs) {
    char path[4096];
    const std::string link = "/proc/self/fd/" + std::to_string(fd);
    const ssize_t n = ::readlink(link.c_str(), path, sizeof path - 1);
    syncCalls.push_back(std::string(call) + " " +
                        (n > 0 ? std::string(path, static_cast<std::size_t>(n)) : "?"));
  }
  return 0;
}

template <typename Fn>
Fn next(const char* name) {
  return reinterpret_cast<Fn>(::dlsym(RTLD_NEXT, name));
}
}  // namespace

extern "C" int fsync(int fd) {
  static const auto real = next<int (*)(int)>("fsync");
  recordSync("fsync", fd);
  return real(fd);
}
extern "C" int fdatasync(int fd) {
  static const auto real = next<int (*)(int)>("fdatasync");
  recordSync("fdatasync", fd);
  return real(fd);
}
extern "C" int syncfs(int fd) noexcept {
  static const auto real = next<int (*)(int)>("syncfs");
  recordSync("syncfs", fd);
  return real(fd);
}

namespace alignd {
namespace {

namespace fs = std::filesystem;

// Before main, while the process has one thread: the tmpfs mounts below work
// as any user (a mount namespace, and a user namespace where needed).
const std::string kPrivateMounts = test::enterPrivateMounts();

class StorageTest : public ::testing::Test {
 protected:
  void SetUp() override {
    std::string tmpl = (fs::temp_directory_path() / "alignd_storage_XXXXXX").string();
    ASSERT_NE(mkdtemp(tmpl.data()), nullptr);
    dir_ = tmpl;
  }
  void TearDown() override {
    for (const auto& m : mounts_) ::umount2(m.c_str(), MNT_DETACH);
    std::error_code ec;
    fs::permissions(dir_, fs::perms::owner_all, fs::perm_options::add, ec);
    fs::remove_all(dir_, ec);
  }

  static cv::Mat noise(cv::Size size, int type, int seed) {
    cv::Mat m(size, type);
    cv::RNG rng(static_cast<std::uint64_t>(seed) * 7 + 3);
    rng.fill(m, cv::RNG::UNIFORM, 0, type == CV_16UC1 ? 65536 : 256);
    return m;
  }

  // Options for a test root: no free-space reserve (the test machine's /tmp may
  // be small), everything else as configured by default.
  static StorageOptions options(const fs::path& root) {
    StorageOptions o;
    o.root = root;
    o.minFreeBytes = 0;
    return o;
  }

  // Fills `pool` frames with noise and builds a set of `cameras` of them.
  static FrameSet makeSet(FramePool& pool, int cameras, std::uint64_t seq,
                          std::vector<cv::Mat>& images) {
    FrameSet set;
    set.seq = seq;
    set.cameras = cameras;
    set.disparityPx = 12.3456789 + static_cast<double>(seq);
    set.disparitySource = DisparitySource::kTracked;
    set.alignNs = 15'240'123;
    images.clear();
    for (int i = 0; i < cameras; ++i) {
      Frame* f = pool.tryAcquire();
      EXPECT_NE(f, nullptr);
      noise(pool.size(), pool.type(), static_cast<int>(seq) * 10 + i).copyTo(f->image);
      f->info.camera = i;
      f->info.timestampNs =
          1'700'000'000'000'000'000 + static_cast<std::int64_t>(seq) * 50'000'000 + i;
      set.frames[static_cast<std::size_t>(i)] = f;
      images.push_back(f->image.clone());
    }
    return set;
  }
  static void releaseSet(FramePool& pool, FrameSet& set) {
    for (int i = 0; i < set.cameras; ++i) pool.release(set.frames[static_cast<std::size_t>(i)]);
  }

  // Every file under `root` whose name begins with '.' or ends in ".tmp".
  static std::vector<std::string> temporaries(const fs::path& root) {
    std::vector<std::string> out;
    for (const auto& e : fs::recursive_directory_iterator(root)) {
      const std::string n = e.path().filename().string();
      if (n.front() == '.' || (n.size() > 4 && n.substr(n.size() - 4) == ".tmp")) {
        out.push_back(e.path().string());
      }
    }
    return out;
  }

  // Mounts a tmpfs of `options` on a new directory; empty when not possible.
  fs::path mountTmpfs(const std::string& name, const std::string& options) {
    const fs::path m = dir_ / name;
    fs::create_directories(m);
    if (::mount("tmpfs", m.c_str(), "tmpfs", 0, options.c_str()) != 0) return {};
    mounts_.push_back(m);
    return m;
  }

  fs::path dir_;
  std::vector<fs::path> mounts_;
};

struct FormatCase {
  ImageFormat format;
  int type;
  const char* ext;
  TiffCodec codec = TiffCodec::kNone;
  int level = 1;
};

class StorageFormats : public StorageTest, public ::testing::WithParamInterface<FormatCase> {};

TEST_P(StorageFormats, FilesReadBackToTheSamePixelsAndTheIndexMatches) {
  const FormatCase c = GetParam();
  const cv::Size size(61, 37);  // odd width: no stride assumptions
  FramePool pool(8, size, c.type);
  StorageOptions o = options(dir_ / "out");
  o.cameras = 2;
  o.format = c.format;
  o.tiffCodec = c.codec;
  o.tiffLevel = c.level;
  auto w = SessionWriter::open(o);
  ASSERT_TRUE(w.isOk()) << w.message();
  const fs::path session = w.value()->sessionDir();

  std::vector<std::vector<cv::Mat>> written;
  for (std::uint64_t seq = 0; seq < 3; ++seq) {
    std::vector<cv::Mat> images;
    FrameSet set = makeSet(pool, 2, seq, images);
    const Status s = w.value()->write(set);
    ASSERT_TRUE(s.isOk()) << s.message();
    written.push_back(images);
    releaseSet(pool, set);
  }
  ASSERT_TRUE(w.value()->close().isOk());
  const StorageCounters k = w.value()->counters();
  EXPECT_EQ(k.setsWritten, 3u);
  EXPECT_EQ(k.filesWritten, 6u);
  EXPECT_EQ(k.writeErrors, 0u);
  EXPECT_GT(k.bytesWritten, 6u * size.area() * CV_ELEM_SIZE(c.type) / 2);

  std::ifstream headerIn(session / "index.csv");
  std::string header;
  std::getline(headerIn, header);
  EXPECT_EQ(header,
            "seq,t_cam0_ns,t_cam1_ns,disparity_px,disparity_source,align_ms,ssim,file_cam0,"
            "file_cam1");

  auto rows = readIndex(session / "index.csv");
  ASSERT_TRUE(rows.isOk()) << rows.message();
  ASSERT_EQ(rows->size(), 3u);
  for (std::size_t r = 0; r < 3; ++r) {
    const IndexRow& row = rows.value()[r];
    EXPECT_EQ(row.seq, r);
    ASSERT_EQ(row.timestampsNs.size(), 2u);
    EXPECT_EQ(row.timestampsNs[1],
              1'700'000'000'000'000'000 + static_cast<std::int64_t>(r) * 50'000'000 + 1);
    EXPECT_NEAR(row.disparityPx, 12.345679 + static_cast<double>(r), 1e-9);
    EXPECT_EQ(row.disparitySource, "tracked");
    EXPECT_NEAR(row.alignMs, 15.240, 1e-9);
    EXPECT_FALSE(row.ssim.has_value()) << "no score given: the column stays empty";
    ASSERT_EQ(row.files.size(), 2u);
    for (int cam = 0; cam < 2; ++cam) {
      char want[32];
      std::snprintf(want, sizeof want, "cam%d/%06zu.%s", cam, r, c.ext);
      EXPECT_EQ(row.files[static_cast<std::size_t>(cam)], want);
      const cv::Mat back = cv::imread((session / row.files[static_cast<std::size_t>(cam)]).string(),
                                      cv::IMREAD_UNCHANGED);
      ASSERT_FALSE(back.empty()) << want;
      ASSERT_EQ(back.type(), c.type) << want;
      EXPECT_EQ(cv::norm(back, written[r][static_cast<std::size_t>(cam)], cv::NORM_INF), 0.0)
          << want;
    }
  }
  EXPECT_TRUE(temporaries(session).empty()) << temporaries(session).front();
}

INSTANTIATE_TEST_SUITE_P(
    Formats, StorageFormats,
    ::testing::Values(FormatCase{ImageFormat::kPgm, CV_8UC1, "pgm"},
                      FormatCase{ImageFormat::kPgm, CV_16UC1, "pgm"},
                      FormatCase{ImageFormat::kTiff, CV_8UC1, "tif"},
                      FormatCase{ImageFormat::kTiff, CV_16UC1, "tif"},
                      FormatCase{ImageFormat::kTiff, CV_8UC1, "tif", TiffCodec::kDeflate, 1},
                      FormatCase{ImageFormat::kTiff, CV_16UC1, "tif", TiffCodec::kDeflate, 6},
                      FormatCase{ImageFormat::kTiff, CV_8UC1, "tif", TiffCodec::kZstd, 1},
                      FormatCase{ImageFormat::kTiff, CV_16UC1, "tif", TiffCodec::kZstd, 9},
                      FormatCase{ImageFormat::kPng, CV_8UC1, "png"},
                      FormatCase{ImageFormat::kPng, CV_16UC1, "png"}),
    [](const auto& p) {
      return std::string(p.param.ext) +
             (p.param.codec == TiffCodec::kNone ? "" : toString(p.param.codec)) +
             (p.param.type == CV_16UC1 ? "16" : "8");
    });

TEST_F(StorageTest, Pgm16IsBigEndianWithMaxval65535) {
  FramePool pool(2, cv::Size(2, 1), CV_16UC1);
  StorageOptions o = options(dir_);
  o.cameras = 1;
  auto w = SessionWriter::open(o);
  ASSERT_TRUE(w.isOk()) << w.message();
  Frame* f = pool.tryAcquire();
  f->image.at<std::uint16_t>(0, 0) = 0x0102;
  f->image.at<std::uint16_t>(0, 1) = 0xA0B0;
  FrameSet set;
  set.cameras = 1;
  set.frames[0] = f;
  ASSERT_TRUE(w.value()->write(set).isOk());
  std::ifstream in(w.value()->sessionDir() / "cam0" / "000000.pgm", std::ios::binary);
  const std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  EXPECT_EQ(bytes, std::string("P5\n2 1\n65535\n\x01\x02\xA0\xB0", 17));
  pool.release(f);
}

TEST_F(StorageTest, ThreeCamerasIndexByHeaderNames) {
  FramePool pool(3, cv::Size(8, 8), CV_8UC1);
  StorageOptions o = options(dir_);
  o.cameras = 3;
  o.format = ImageFormat::kPng;
  auto w = SessionWriter::open(o);
  ASSERT_TRUE(w.isOk());
  std::vector<cv::Mat> images;
  FrameSet set = makeSet(pool, 3, 42, images);
  ASSERT_TRUE(w.value()->write(set).isOk());
  releaseSet(pool, set);
  auto rows = readIndex(w.value()->sessionDir() / "index.csv");
  ASSERT_TRUE(rows.isOk()) << rows.message();
  ASSERT_EQ(rows->size(), 1u);
  EXPECT_EQ(rows.value()[0].seq, 42u);
  ASSERT_EQ(rows.value()[0].files.size(), 3u);
  EXPECT_EQ(rows.value()[0].files[2], "cam2/000042.png");
  EXPECT_EQ(rows.value()[0].timestampsNs.size(), 3u);
}

TEST_F(StorageTest, TwoOpensInTheSameSecondGetTwoDirectories) {
  StorageOptions o = options(dir_ / "sessions");  // created when missing
  auto a = SessionWriter::open(o);
  auto b = SessionWriter::open(o);
  auto c = SessionWriter::open(o);
  ASSERT_TRUE(a.isOk() && b.isOk() && c.isOk()) << a.message() << b.message() << c.message();
  std::set<fs::path> dirs = {a.value()->sessionDir(), b.value()->sessionDir(),
                             c.value()->sessionDir()};
  EXPECT_EQ(dirs.size(), 3u);
  for (const auto& d : dirs) {
    EXPECT_TRUE(fs::is_directory(d / "cam0")) << d;
    EXPECT_TRUE(fs::is_directory(d / "cam1")) << d;
    EXPECT_TRUE(fs::exists(d / "index.csv")) << d;
    EXPECT_EQ(d.parent_path(), o.root);
  }
  // <UTC yyyymmddTHHMMSSZ>[-n]
  const std::string name = a.value()->sessionDir().filename().string();
  ASSERT_GE(name.size(), 16u);
  EXPECT_EQ(name[8], 'T');
  EXPECT_EQ(name[15], 'Z');
}

TEST_F(StorageTest, RootUnderAFileIsAnErrorNamingThePath) {
  std::ofstream(dir_ / "plainfile") << "x";
  StorageOptions o = options(dir_ / "plainfile" / "sessions");
  auto w = SessionWriter::open(o);
  ASSERT_FALSE(w.isOk());
  EXPECT_NE(w.message().find(o.root.string()), std::string::npos) << w.message();
  EXPECT_NE(w.message().find("Not a directory"), std::string::npos) << w.message();
}

TEST_F(StorageTest, ReadOnlyRootIsAnErrorNamingThePath) {
  fs::path root;
  if (geteuid() == 0) {
    // Permission bits do not stop root: use a read-only mount.
    root = mountTmpfs("ro", "size=64k,mode=0755");
    ASSERT_FALSE(root.empty()) << "cannot mount a tmpfs: " << std::strerror(errno) << " "
                               << kPrivateMounts;
    ASSERT_EQ(::mount(nullptr, root.c_str(), nullptr, MS_REMOUNT | MS_RDONLY, nullptr), 0)
        << std::strerror(errno);
  } else {
    root = dir_ / "ro";
    fs::create_directories(root);
    fs::permissions(root, fs::perms::owner_read | fs::perms::owner_exec);
  }
  StorageOptions o = options(root);
  auto w = SessionWriter::open(o);
  ASSERT_FALSE(w.isOk());
  EXPECT_NE(w.message().find(root.string()), std::string::npos) << w.message();
  EXPECT_TRUE(w.message().find("EROFS") != std::string::npos ||
              w.message().find("EACCES") != std::string::npos)
      << w.message();
}

TEST_F(StorageTest, FullFilesystemLeavesNoPartialFileAndNoRow) {
  const fs::path root = mountTmpfs("full", "size=1m");
  ASSERT_FALSE(root.empty()) << "cannot mount a 1 MiB tmpfs: " << std::strerror(errno) << " "
                             << kPrivateMounts;
  // 2 cameras x 128 KiB per set: the eighth set cannot fit in 1 MiB.
  FramePool pool(4, cv::Size(256, 256), CV_16UC1);
  StorageOptions o = options(root);
  o.cameras = 2;
  o.format = ImageFormat::kPgm;
  auto w = SessionWriter::open(o);
  ASSERT_TRUE(w.isOk()) << w.message();
  SessionWriter& writer = *w.value();
  Status failed = Status::ok();
  std::uint64_t failedSeq = 0;
  for (std::uint64_t seq = 0; seq < 20 && failed.isOk(); ++seq) {
    std::vector<cv::Mat> images;
    FrameSet set = makeSet(pool, 2, seq, images);
    failed = writer.write(set);
    failedSeq = seq;
    releaseSet(pool, set);
  }
  ASSERT_FALSE(failed.isOk()) << "20 sets of 256 KiB fitted in a 1 MiB filesystem";
  EXPECT_NE(failed.message().find("ENOSPC"), std::string::npos) << failed.message();
  EXPECT_NE(failed.message().find(writer.sessionDir().string()), std::string::npos)
      << failed.message();
  EXPECT_EQ(writer.counters().writeErrors, 1u);
  EXPECT_EQ(writer.counters().setsWritten, failedSeq);
  EXPECT_EQ(writer.state(), StorageState::kFull);
  EXPECT_EQ(writer.counters().fullEvents, 1u);
  EXPECT_EQ(writer.counters().setsNotStored, 1u);
  EXPECT_NE(writer.lastError().find("ENOSPC"), std::string::npos) << writer.lastError();

  // Still full: the next set is counted, and the disk is not touched again.
  {
    std::vector<cv::Mat> images;
    FrameSet set = makeSet(pool, 2, failedSeq + 1, images);
    EXPECT_FALSE(writer.write(set).isOk());
    releaseSet(pool, set);
  }
  EXPECT_EQ(writer.counters().setsNotStored, 2u);
  EXPECT_EQ(writer.counters().writeErrors, 1u) << "a full writer must not retry every set";

  const fs::path session = writer.sessionDir();
  char name[32];
  std::snprintf(name, sizeof name, "%06llu.pgm", static_cast<unsigned long long>(failedSeq));
  EXPECT_FALSE(fs::exists(session / "cam0" / name)) << "a file of the failed set stayed";
  EXPECT_FALSE(fs::exists(session / "cam1" / name)) << "a file of the failed set stayed";
  EXPECT_TRUE(temporaries(session).empty()) << temporaries(session).front();

  auto rows = readIndex(session / "index.csv");
  ASSERT_TRUE(rows.isOk()) << rows.message();
  ASSERT_EQ(rows->size(), failedSeq);
  std::size_t files = 0;
  for (const auto& e : fs::recursive_directory_iterator(session)) {
    if (e.is_regular_file() && e.path().extension() == ".pgm") ++files;
  }
  EXPECT_EQ(files, 2 * failedSeq) << "files on disk and index rows disagree";
  for (const auto& row : rows.value()) {
    for (const auto& f : row.files) {
      const cv::Mat back = cv::imread((session / f).string(), cv::IMREAD_UNCHANGED);
      EXPECT_EQ(back.size(), cv::Size(256, 256)) << f;
    }
  }
  EXPECT_TRUE(writer.close().isOk());
}

TEST_F(StorageTest, PreviewsForTheFirstAndEveryNthSet) {
  FramePool pool(4, cv::Size(40, 30), CV_8UC1);
  StorageOptions o = options(dir_);
  o.previewEvery = 2;
  o.previewCrop = cv::Rect(5, 4, 20, 10);
  auto w = SessionWriter::open(o);
  ASSERT_TRUE(w.isOk()) << w.message();
  std::vector<cv::Mat> last;
  for (std::uint64_t seq = 1; seq <= 5; ++seq) {
    std::vector<cv::Mat> images;
    FrameSet set = makeSet(pool, 2, seq, images);
    ASSERT_TRUE(w.value()->write(set).isOk());
    releaseSet(pool, set);
    if (seq == 4) last = images;
  }
  const fs::path previews = w.value()->sessionDir() / "previews";
  std::set<std::string> names;
  for (const auto& e : fs::directory_iterator(previews)) names.insert(e.path().filename().string());
  EXPECT_EQ(names, (std::set<std::string>{"overlay_000001.png", "overlay_000002.png",
                                          "overlay_000004.png"}));
  const cv::Mat overlay = cv::imread((previews / "overlay_000004.png").string(), cv::IMREAD_COLOR);
  ASSERT_EQ(overlay.size(), cv::Size(20, 10));
  cv::Mat ch[3];
  cv::split(overlay, ch);
  EXPECT_EQ(cv::norm(ch[1], last[0](o.previewCrop), cv::NORM_INF), 0.0) << "green = reference";
  EXPECT_EQ(cv::norm(ch[0], last[1](o.previewCrop), cv::NORM_INF), 0.0) << "blue = other";
  EXPECT_EQ(cv::norm(ch[2], last[1](o.previewCrop), cv::NORM_INF), 0.0) << "red = other";
}

TEST_F(StorageTest, OverlayScales16BitToEightBit) {
  cv::Mat ref(2, 2, CV_16UC1, cv::Scalar(4095));
  cv::Mat other(2, 2, CV_16UC1, cv::Scalar(0));
  other.at<std::uint16_t>(1, 1) = 4095;
  const cv::Mat o = makeOverlay(ref, other);
  ASSERT_EQ(o.type(), CV_8UC3);
  EXPECT_EQ(o.at<cv::Vec3b>(0, 0), cv::Vec3b(0, 255, 0));
  EXPECT_EQ(o.at<cv::Vec3b>(1, 1), cv::Vec3b(255, 255, 255));
  EXPECT_TRUE(makeOverlay(ref, cv::Mat(3, 3, CV_16UC1)).empty()) << "sizes differ";
}

TEST_F(StorageTest, WrongSetsAreRejectedAndCounted) {
  FramePool pool(2, cv::Size(8, 8), CV_8UC1);
  StorageOptions o = options(dir_);
  auto w = SessionWriter::open(o);
  ASSERT_TRUE(w.isOk());
  FrameSet set;
  set.cameras = 2;
  set.frames[0] = pool.tryAcquire();  // frames[1] missing
  EXPECT_FALSE(w.value()->write(set).isOk());
  EXPECT_EQ(w.value()->counters().writeErrors, 1u);
  pool.release(set.frames[0]);

  o.cameras = 0;
  EXPECT_FALSE(SessionWriter::open(o).isOk());
  o.cameras = 2;
  o.pngLevel = 10;
  EXPECT_FALSE(SessionWriter::open(o).isOk());
}

TEST_F(StorageTest, SsimIsRecordedWhenGivenAndEmptyOtherwise) {
  FramePool pool(2, cv::Size(8, 8), CV_8UC1);
  auto w = SessionWriter::open(options(dir_));
  ASSERT_TRUE(w.isOk()) << w.message();
  for (std::uint64_t seq = 0; seq < 2; ++seq) {
    std::vector<cv::Mat> images;
    FrameSet set = makeSet(pool, 2, seq, images);
    const Status s = seq == 0 ? w.value()->write(set, 0.91234) : w.value()->write(set);
    ASSERT_TRUE(s.isOk()) << s.message();
    releaseSet(pool, set);
  }
  auto rows = readIndex(w.value()->sessionDir() / "index.csv");
  ASSERT_TRUE(rows.isOk()) << rows.message();
  ASSERT_EQ(rows->size(), 2u);
  ASSERT_TRUE(rows.value()[0].ssim.has_value());
  EXPECT_NEAR(*rows.value()[0].ssim, 0.9123, 1e-12);
  EXPECT_FALSE(rows.value()[1].ssim.has_value());
  std::ifstream in(w.value()->sessionDir() / "index.csv");
  std::string line;
  std::getline(in, line);
  std::getline(in, line);
  std::getline(in, line);
  EXPECT_NE(line.find(",15.240,,cam0/000001.pgm,"), std::string::npos) << line;
}

// With telemetry the index gets the pose columns, last: each set's pose from
// its record, empty where a part is unknown; readIndex() reads them back.
TEST_F(StorageTest, PoseColumnsCarryEachSetsPoseAndStayEmptyWhenUnknown) {
  FramePool pool(2, cv::Size(16, 8), CV_8UC1);
  StorageOptions o = options(dir_);
  o.poseColumns = true;
  auto w = SessionWriter::open(o);
  ASSERT_TRUE(w.isOk()) << w.message();
  std::vector<cv::Mat> images;
  SetItem item;
  item.aligned = makeSet(pool, 2, 0, images);
  item.record.pose.latDeg = -33.123456789;
  item.record.pose.lonDeg = 151.000000012;
  item.record.pose.altMslM = 102.5;
  item.record.pose.altAglM = 80.25;
  item.record.pose.rollDeg = 1.5;
  item.record.pose.pitchDeg = -2.25;
  item.record.pose.yawDeg = 359.5;
  item.record.pose.telemetryAgeMs = 12.5;
  ASSERT_TRUE(w.value()->write(item).isOk());
  releaseSet(pool, item.aligned);
  item.aligned = makeSet(pool, 2, 1, images);
  item.record.pose = SetPose{};  // no telemetry for this set
  ASSERT_TRUE(w.value()->write(item).isOk());
  releaseSet(pool, item.aligned);
  ASSERT_TRUE(w.value()->close().isOk());

  std::ifstream in(w.value()->sessionDir() / "index.csv");
  std::string header, first, second;
  std::getline(in, header);
  std::getline(in, first);
  std::getline(in, second);
  const std::string tail =
      ",lat_deg,lon_deg,alt_msl_m,alt_agl_m,roll_deg,pitch_deg,yaw_deg,telemetry_age_ms";
  ASSERT_GE(header.size(), tail.size());
  EXPECT_EQ(header.substr(header.size() - tail.size()), tail) << header;
  EXPECT_NE(first.find(",-33.123456789,151.000000012,102.500,80.250,1.5000,-2.2500,359.5000,"
                       "12.500"),
            std::string::npos)
      << first;
  EXPECT_EQ(second.substr(second.size() - 8), ",,,,,,,,") << second;
  auto rows = readIndex(w.value()->sessionDir() / "index.csv");
  ASSERT_TRUE(rows) << rows.message();
  ASSERT_EQ(rows->size(), 2u);
  EXPECT_DOUBLE_EQ(rows.value()[0].pose.latDeg, -33.123456789);
  EXPECT_DOUBLE_EQ(rows.value()[0].pose.lonDeg, 151.000000012);
  EXPECT_DOUBLE_EQ(rows.value()[0].pose.yawDeg, 359.5);
  EXPECT_DOUBLE_EQ(rows.value()[0].pose.telemetryAgeMs, 12.5);
  EXPECT_FALSE(rows.value()[1].pose.hasPosition());
  EXPECT_TRUE(std::isnan(rows.value()[1].pose.altAglM));
}

TEST_F(StorageTest, CompressedTiffIsTaggedAndLeavesTheFrameUntouched) {
  for (TiffCodec codec : {TiffCodec::kDeflate, TiffCodec::kZstd}) {
    FramePool pool(2, cv::Size(64, 48), CV_16UC1);
    StorageOptions o = options(dir_ / toString(codec));
    o.format = ImageFormat::kTiff;
    o.tiffCodec = codec;
    auto w = SessionWriter::open(o);
    ASSERT_TRUE(w.isOk()) << w.message();
    std::vector<cv::Mat> images;
    FrameSet set = makeSet(pool, 2, 0, images);
    // A smooth ramp: the predictor has work to do, and the file must shrink.
    for (int y = 0; y < 48; ++y) {
      for (int x = 0; x < 64; ++x) {
        set.frames[0]->image.at<std::uint16_t>(y, x) = static_cast<std::uint16_t>(1000 + 7 * x + y);
      }
    }
    const cv::Mat before = set.frames[0]->image.clone();
    ASSERT_TRUE(w.value()->write(set).isOk());
    EXPECT_EQ(cv::norm(before, set.frames[0]->image, cv::NORM_INF), 0.0)
        << toString(codec) << ": the predictor altered the borrowed frame";
    const fs::path file = w.value()->sessionDir() / "cam0" / "000000.tif";
    TIFF* tif = TIFFOpen(file.c_str(), "r");
    ASSERT_NE(tif, nullptr) << file;
    std::uint16_t compression = 0;
    std::uint16_t predictor = 0;
    TIFFGetField(tif, TIFFTAG_COMPRESSION, &compression);
    TIFFGetField(tif, TIFFTAG_PREDICTOR, &predictor);
    TIFFClose(tif);
    EXPECT_EQ(compression,
              codec == TiffCodec::kZstd ? COMPRESSION_ZSTD : COMPRESSION_ADOBE_DEFLATE);
    EXPECT_EQ(predictor, PREDICTOR_HORIZONTAL);
    EXPECT_LT(fs::file_size(file), 64u * 48u * 2u / 2u) << toString(codec);
    const cv::Mat back = cv::imread(file.string(), cv::IMREAD_UNCHANGED);
    ASSERT_FALSE(back.empty());
    EXPECT_EQ(cv::norm(back, before, cv::NORM_INF), 0.0);
    releaseSet(pool, set);
  }
}

struct PolicyCase {
  FsyncPolicy policy;
  std::int64_t intervalMs;
  std::vector<std::string> atOpen, perSet;  // flushes, as named by flushed() below
};

void PrintTo(const PolicyCase& c, std::ostream* os) {
  *os << toString(c.policy) << ", interval " << c.intervalMs << " ms";
}

class StoragePolicies : public StorageTest, public ::testing::WithParamInterface<PolicyCase> {
 protected:
  void SetUp() override {
    StorageTest::SetUp();
    std::lock_guard<std::mutex> lock(syncMutex);
    syncCalls.clear();
    recordSyncs = true;
  }
  void TearDown() override {
    {
      std::lock_guard<std::mutex> lock(syncMutex);
      recordSyncs = false;
    }
    StorageTest::TearDown();
  }
  // The flushes recorded since the last call, sorted, each as its call and
  // what it flushed: root/, session/, cam0/ (a directory), cam0/frame (a
  // frame file, or its temporary before the rename), index.csv.
  std::vector<std::string> flushed(const fs::path& session) {
    std::vector<std::string> calls;
    {
      std::lock_guard<std::mutex> lock(syncMutex);
      calls.swap(syncCalls);
    }
    const fs::path root = fs::canonical(dir_);
    const fs::path sess = fs::canonical(session);
    std::vector<std::string> out;
    for (const std::string& c : calls) {
      const auto blank = c.find(' ');
      const fs::path p = c.substr(blank + 1);
      std::string what = p.string();
      if (p == root) {
        what = "root/";
      } else if (p == sess) {
        what = "session/";
      } else if (p.parent_path() == sess && p.filename() == "index.csv") {
        what = "index.csv";
      } else if (p.parent_path() == sess) {
        what = p.filename().string() + "/";
      } else if (p.parent_path().parent_path() == sess) {
        what = p.parent_path().filename().string() + "/frame";
      }
      out.push_back(c.substr(0, blank) + " " + what);
    }
    std::sort(out.begin(), out.end());
    return out;
  }
};

std::vector<std::string> sorted(std::vector<std::string> v) {
  std::sort(v.begin(), v.end());
  return v;
}

// What each policy flushes, observed at the system calls (the header says
// what each guarantees; a power cut cannot be produced here, the flushes can).
TEST_P(StoragePolicies, FlushesWhatThePolicySays) {
  const PolicyCase c = GetParam();
  FramePool pool(2, cv::Size(16, 8), CV_8UC1);
  StorageOptions o = options(dir_);
  o.fsync = c.policy;
  o.fsyncIntervalMs = c.intervalMs;
  auto w = SessionWriter::open(o);
  ASSERT_TRUE(w.isOk()) << w.message();
  const fs::path session = w.value()->sessionDir();
  std::uint64_t expected = c.atOpen.size();
  EXPECT_EQ(flushed(session), sorted(c.atOpen)) << "at open";
  for (std::uint64_t seq = 0; seq < 3; ++seq) {
    std::vector<cv::Mat> images;
    FrameSet set = makeSet(pool, 2, seq, images);
    ASSERT_TRUE(w.value()->write(set).isOk());
    releaseSet(pool, set);
    EXPECT_EQ(flushed(session), sorted(c.perSet)) << "set " << seq;
    expected += c.perSet.size();
  }
  // The writer's own count agrees with what it did.
  EXPECT_EQ(w.value()->counters().syncs, expected);
  ASSERT_TRUE(w.value()->close().isOk());
  EXPECT_EQ(flushed(session), std::vector<std::string>{"syncfs session/"}) << "close() syncs";
  EXPECT_EQ(w.value()->counters().syncs, expected + 1);
  EXPECT_EQ(w.value()->state(), StorageState::kClosed);
  std::vector<cv::Mat> images;
  FrameSet set = makeSet(pool, 2, 9, images);
  EXPECT_FALSE(w.value()->write(set).isOk()) << "write after close";
  releaseSet(pool, set);
}

// The session's entry in the root, the session directory and the index
// header, when any flushing is asked for.
const std::vector<std::string> kOpenFlushes = {"fdatasync index.csv", "fsync session/",
                                               "fsync root/"};

INSTANTIATE_TEST_SUITE_P(
    Fsync, StoragePolicies,
    ::testing::Values(PolicyCase{FsyncPolicy::kNone, 0, {}, {}},
                      // one commit per set when the interval is 0, none within an hour
                      PolicyCase{FsyncPolicy::kIndex, 0, kOpenFlushes, {"syncfs session/"}},
                      PolicyCase{FsyncPolicy::kIndex, 3'600'000, kOpenFlushes, {}},
                      // 2 files + 2 camera directories + the index
                      PolicyCase{FsyncPolicy::kEveryFrame,
                                 3'600'000,
                                 kOpenFlushes,
                                 {"fdatasync cam0/frame", "fdatasync cam1/frame", "fsync cam0/",
                                  "fsync cam1/", "fdatasync index.csv"}}),
    [](const auto& p) {
      return std::string(toString(p.param.policy)) + "_" + std::to_string(p.param.intervalMs);
    });

TEST_F(StorageTest, FreeSpaceIsCheckedAtMostOncePerInterval) {
  FramePool pool(2, cv::Size(16, 8), CV_8UC1);
  for (std::int64_t interval : {std::int64_t{3'600'000}, std::int64_t{0}}) {
    StorageOptions o = options(dir_ / std::to_string(interval));
    o.minFreeBytes = 1;  // the guard on: it needs the free space
    o.freeCheckIntervalMs = interval;
    auto w = SessionWriter::open(o);
    ASSERT_TRUE(w.isOk()) << w.message();
    for (std::uint64_t seq = 0; seq < 10; ++seq) {
      std::vector<cv::Mat> images;
      FrameSet set = makeSet(pool, 2, seq, images);
      ASSERT_TRUE(w.value()->write(set).isOk());
      releaseSet(pool, set);
    }
    const StorageCounters k = w.value()->counters();
    EXPECT_EQ(k.freeSpaceChecks, interval == 0 ? 11u : 1u) << "interval " << interval;
    EXPECT_GT(k.freeBytes, 0u);
    EXPECT_EQ(w.value()->state(), StorageState::kWriting);
  }
}

TEST_F(StorageTest, MinFreeAboveWhatIsFreeStoresNothingAndSaysWhy) {
  FramePool pool(2, cv::Size(16, 8), CV_8UC1);
  StorageOptions o = options(dir_);
  o.minFreeBytes = std::uint64_t{1} << 60;  // more than any disk here
  o.freeCheckIntervalMs = 0;
  auto w = SessionWriter::open(o);
  ASSERT_TRUE(w.isOk()) << w.message();
  SessionWriter& writer = *w.value();
  EXPECT_EQ(writer.state(), StorageState::kFull);
  EXPECT_STREQ(toString(writer.state()), "storage_full");
  EXPECT_NE(writer.lastError().find("storage.min_free_mb"), std::string::npos)
      << writer.lastError();
  for (std::uint64_t seq = 0; seq < 3; ++seq) {
    std::vector<cv::Mat> images;
    FrameSet set = makeSet(pool, 2, seq, images);
    const Status s = writer.write(set);
    EXPECT_FALSE(s.isOk());
    EXPECT_NE(s.message().find("storage full"), std::string::npos) << s.message();
    releaseSet(pool, set);
  }
  FrameSet broken;  // a bad set while full is counted, and the writer stays full
  broken.cameras = 2;
  EXPECT_FALSE(writer.write(broken).isOk());
  EXPECT_EQ(writer.state(), StorageState::kFull);
  const StorageCounters k = writer.counters();
  EXPECT_EQ(k.setsNotStored, 4u);
  EXPECT_EQ(k.setsWritten, 0u);
  EXPECT_EQ(k.writeErrors, 1u) << "only the bad set: the guard stops before anything fails";
  EXPECT_EQ(k.fullEvents, 1u);
  EXPECT_TRUE(fs::is_empty(writer.sessionDir() / "cam0"));
  auto rows = readIndex(writer.sessionDir() / "index.csv");
  ASSERT_TRUE(rows.isOk()) << rows.message();
  EXPECT_TRUE(rows->empty());
}

// Every file of a directory tree with its bytes and modification time.
std::map<std::string, std::pair<std::string, std::int64_t>> snapshotTree(const fs::path& root) {
  std::map<std::string, std::pair<std::string, std::int64_t>> out;
  for (const auto& e : fs::recursive_directory_iterator(root)) {
    struct stat st {};
    ::stat(e.path().c_str(), &st);
    std::string bytes;
    if (e.is_regular_file()) {
      std::ifstream in(e.path(), std::ios::binary);
      bytes.assign(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
    }
    out[e.path().string()] = {bytes, st.st_mtim.tv_sec * 1'000'000'000 + st.st_mtim.tv_nsec};
  }
  return out;
}

TEST_F(StorageTest, ANewSessionLeavesTheOldOneUntouched) {
  FramePool pool(2, cv::Size(16, 8), CV_8UC1);
  StorageOptions o = options(dir_);
  o.previewEvery = 1;
  fs::path first;
  {
    auto w = SessionWriter::open(o);
    ASSERT_TRUE(w.isOk()) << w.message();
    first = w.value()->sessionDir();
    for (std::uint64_t seq = 0; seq < 2; ++seq) {
      std::vector<cv::Mat> images;
      FrameSet set = makeSet(pool, 2, seq, images);
      ASSERT_TRUE(w.value()->write(set).isOk());
      releaseSet(pool, set);
    }
    // No close(): as after a crash.
  }
  const auto before = snapshotTree(first);
  ASSERT_EQ(before.size(), 2u + 2u * 2u + 1u + 2u + 1u);  // dirs, frames, previews dir+files, index
  auto w = SessionWriter::open(o);
  ASSERT_TRUE(w.isOk()) << w.message();
  EXPECT_NE(w.value()->sessionDir(), first);
  std::vector<cv::Mat> images;
  FrameSet set = makeSet(pool, 2, 0, images);  // the same seq as in the old session
  ASSERT_TRUE(w.value()->write(set).isOk());
  releaseSet(pool, set);
  ASSERT_TRUE(w.value()->close().isOk());
  EXPECT_EQ(snapshotTree(first), before);
}

TEST_F(StorageTest, BadOptionsAreRejectedNamingTheField) {
  StorageOptions o = options(dir_);
  o.format = ImageFormat::kTiff;
  o.tiffCodec = TiffCodec::kDeflate;
  o.tiffLevel = 10;
  auto w = SessionWriter::open(o);
  ASSERT_FALSE(w.isOk());
  EXPECT_NE(w.message().find("tiff_level"), std::string::npos) << w.message();
  o.tiffCodec = TiffCodec::kZstd;
  o.tiffLevel = 19;
  EXPECT_TRUE(SessionWriter::open(o).isOk());
  o.tiffLevel = 0;
  EXPECT_FALSE(SessionWriter::open(o).isOk());
  o = options(dir_);
  o.freeCheckIntervalMs = -1;
  w = SessionWriter::open(o);
  ASSERT_FALSE(w.isOk());
  EXPECT_NE(w.message().find("free_check_ms"), std::string::npos) << w.message();
  o = options(dir_);
  o.fsyncIntervalMs = -5;
  w = SessionWriter::open(o);
  ASSERT_FALSE(w.isOk());
  EXPECT_NE(w.message().find("fsync_interval_ms"), std::string::npos) << w.message();
}

TEST(StorageNames, ParseAndName) {
  EXPECT_EQ(parseTiffCodec("zstd").value(), TiffCodec::kZstd);
  EXPECT_EQ(parseTiffCodec("deflate").value(), TiffCodec::kDeflate);
  EXPECT_EQ(parseTiffCodec("none").value(), TiffCodec::kNone);
  EXPECT_NE(parseTiffCodec("lzw").message().find("'lzw'"), std::string::npos);
  EXPECT_EQ(parseFsyncPolicy("none").value(), FsyncPolicy::kNone);
  EXPECT_EQ(parseFsyncPolicy("index").value(), FsyncPolicy::kIndex);
  EXPECT_EQ(parseFsyncPolicy("every_frame").value(), FsyncPolicy::kEveryFrame);
  EXPECT_NE(parseFsyncPolicy("always").message().find("'always'"), std::string::npos);
  EXPECT_STREQ(toString(FsyncPolicy::kEveryFrame), "every_frame");
  EXPECT_STREQ(toString(StorageState::kWriting), "writing");
}

TEST(ImageFormat, ParsesAndNames) {
  EXPECT_EQ(parseImageFormat("pgm").value(), ImageFormat::kPgm);
  EXPECT_EQ(parseImageFormat("tiff").value(), ImageFormat::kTiff);
  EXPECT_EQ(parseImageFormat("png").value(), ImageFormat::kPng);
  const auto bad = parseImageFormat("jpeg");
  ASSERT_FALSE(bad.isOk());
  EXPECT_NE(bad.message().find("'jpeg'"), std::string::npos);
  EXPECT_STREQ(toString(ImageFormat::kTiff), "tiff");
}

class ReadIndexTest : public StorageTest {
 protected:
  fs::path writeIndex(const std::string& text) {
    const fs::path p = dir_ / "index.csv";
    std::ofstream(p, std::ios::binary) << text;
    return p;
  }
  static constexpr const char* kHeader =
      "seq,t_cam0_ns,t_cam1_ns,disparity_px,disparity_source,align_ms,file_cam0,file_cam1\n";
};

TEST_F(ReadIndexTest, IgnoresATornLastLine) {
  const std::string rows = std::string(kHeader) +
                           "0,100,101,1.5000,fixed,2.000,cam0/000000.pgm,cam1/000000.pgm\n"
                           "1,200,201,1.5000,fixed,2.000,cam0/000001.pgm,cam1/000001.pgm\n";
  // No newline at the end (cut mid-row) ...
  auto r = readIndex(writeIndex(rows + "2,300,301,1.5000,fixed,2.000,cam0/000002.pgm,cam1/0000"));
  ASSERT_TRUE(r.isOk()) << r.message();
  EXPECT_EQ(r->size(), 2u);
  // ... or too few fields.
  r = readIndex(writeIndex(rows + "2,300,301\n"));
  ASSERT_TRUE(r.isOk()) << r.message();
  EXPECT_EQ(r->size(), 2u);
  EXPECT_EQ(r.value()[1].files[1], "cam1/000001.pgm");
}

TEST_F(ReadIndexTest, ReadsTheSsimColumnAndRejectsAGarbledOne) {
  const std::string header =
      "seq,t_cam0_ns,t_cam1_ns,disparity_px,disparity_source,align_ms,ssim,file_cam0,file_cam1\n";
  auto r = readIndex(writeIndex(header + "0,100,101,1.5,fixed,2.0,0.8876,a,b\n"
                                         "1,200,201,1.5,fixed,2.0,,a,b\n"));
  ASSERT_TRUE(r.isOk()) << r.message();
  ASSERT_EQ(r->size(), 2u);
  EXPECT_DOUBLE_EQ(r.value()[0].ssim.value(), 0.8876);
  EXPECT_FALSE(r.value()[1].ssim.has_value());
  r = readIndex(writeIndex(header + "0,100,101,1.5,fixed,2.0,high,a,b\n"
                                    "1,200,201,1.5,fixed,2.0,,a,b\n"));
  ASSERT_FALSE(r.isOk());
  EXPECT_NE(r.message().find("'ssim'"), std::string::npos) << r.message();
}

TEST_F(ReadIndexTest, MalformedMiddleLineIsAnErrorNamingTheLine) {
  auto r = readIndex(writeIndex(std::string(kHeader) + "0,100,101,1.5,fixed,2.0,a,b\n"
                                                       "1,2x0,201,1.5,fixed,2.0,a,b\n"
                                                       "2,300,301,1.5,fixed,2.0,a,b\n"));
  ASSERT_FALSE(r.isOk());
  EXPECT_NE(r.message().find("line 3"), std::string::npos) << r.message();
  EXPECT_NE(r.message().find("t_cam0_ns"), std::string::npos) << r.message();

  r = readIndex(writeIndex(std::string(kHeader) + "0,100\n1,200,201,1.5,fixed,2.0,a,b\n"));
  ASSERT_FALSE(r.isOk());
  EXPECT_NE(r.message().find("line 2"), std::string::npos) << r.message();

  r = readIndex(writeIndex("seq,t_cam0_ns,file_cam0\n"));
  ASSERT_FALSE(r.isOk());
  EXPECT_NE(r.message().find("disparity_px"), std::string::npos) << r.message();
}

}  // namespace
}  // namespace alignd
