// The TIFF frame files' metadata as exiftool (Debian libimage-exiftool-perl)
// reads it: every EXIF, GPS and XMP tag alignd writes, read back, and exiftool's
// own validation (-validate -warning -a) finding nothing to report. Skips when
// exiftool is not installed (tools/install-deps test installs it).

#include <unistd.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <sstream>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "daemon/core/frame_pool.h"
#include "daemon/storage/session_writer.h"
#include "tests/support/process.h"

namespace alignd {
namespace {

namespace fs = std::filesystem;

bool haveExiftool() {
  return std::system("exiftool -ver >/dev/null 2>&1") == 0;
}

// 2026-12-21 23:59:58.123456 UTC, in nanoseconds since the epoch (789 ns below
// what EXIF's microsecond sub-seconds keep).
constexpr std::int64_t kCaptureUtcNs = 1797897598123456789;

class TiffMetadataTest : public ::testing::Test {
 protected:
  void SetUp() override {
    if (!haveExiftool()) GTEST_SKIP() << "exiftool not installed (tools/install-deps test)";
  }

  // Writes one set of two 8-bit frames (or 16-bit) as TIFF; the session directory.
  fs::path writeSet(StorageOptions o, const SetPose& pose, std::int64_t utcNs, int type = CV_8UC1,
                    std::vector<cv::Mat>* written = nullptr) {
    o.root = dir_.path() / ("out" + std::to_string(sessions_++));
    o.minFreeBytes = 0;
    o.format = ImageFormat::kTiff;
    auto w = SessionWriter::open(o);
    EXPECT_TRUE(w.isOk()) << w.message();
    if (!w.isOk()) return {};
    FramePool pool(2, cv::Size(64, 48), type);
    SetItem item;
    item.aligned.seq = 7;
    item.aligned.cameras = 2;
    for (int c = 0; c < 2; ++c) {
      Frame* f = pool.tryAcquire();
      cv::RNG rng(static_cast<std::uint64_t>(c) + 11);
      rng.fill(f->image, cv::RNG::UNIFORM, 0, type == CV_16UC1 ? 65536 : 256);
      f->info.camera = c;
      f->info.timestampNs = kCaptureUtcNs + c * 1000;  // the pairing clock
      item.aligned.frames[static_cast<std::size_t>(c)] = f;
      if (written != nullptr) written->push_back(f->image.clone());
    }
    item.record.captureUtcNs = utcNs;
    item.record.pose = pose;
    const Status s = w.value()->write(item);
    EXPECT_TRUE(s.isOk()) << s.message();
    for (int c = 0; c < 2; ++c) pool.release(item.aligned.frames[static_cast<std::size_t>(c)]);
    const fs::path dir = w.value()->sessionDir();
    EXPECT_TRUE(w.value()->close().isOk());
    return dir;
  }

  // exiftool's reading of every tag of `file`, numeric values (-n), by group.
  static nlohmann::json tags(const fs::path& file) {
    const test::RunResult r =
        test::run({"/usr/bin/exiftool", "-j", "-n", "-a", "-G1", file.string()});
    EXPECT_EQ(r.code, 0) << r.err;
    const auto j = nlohmann::json::parse(r.out, nullptr, false);
    EXPECT_TRUE(j.is_array() && j.size() == 1) << r.out;
    return j.is_array() && !j.empty() ? j[0] : nlohmann::json::object();
  }

  // What `exiftool -validate -warning -a` prints beyond "Validate: OK".
  static std::string validationReport(const fs::path& file) {
    const test::RunResult r =
        test::run({"/usr/bin/exiftool", "-validate", "-warning", "-a", file.string()});
    EXPECT_EQ(r.code, 0) << r.err;
    return r.out + r.err;
  }

  static FrameTags fullTags(int camera) {
    FrameTags t;
    t.make = "Example Optics";
    t.model = "NIR-1280";
    t.band = camera == 0 ? "NIR850" : "NIR940";
    t.wavelengthNm = camera == 0 ? 850.0 : 940.0;
    t.rigName = "alignd-test-rig";
    t.rigCameraIndex = camera;
    t.focalLengthMm = 8.0;
    t.focalPlaneXPerMm = 1000.0 / 4.8;  // 4.8 µm pixels
    t.focalPlaneYPerMm = 1000.0 / 4.8 * 1.001;
    return t;
  }

  test::TempDir dir_{"alignd-tiff-metadata"};
  int sessions_ = 0;
};

TEST_F(TiffMetadataTest, BaselineFileValidatesWithoutWarnings) {
  // No tags, no pose: what every TIFF frame has (today's 2 warnings were the
  // missing XResolution and YResolution).
  const fs::path dir = writeSet(StorageOptions{}, SetPose{}, kCaptureUtcNs);
  for (const char* f : {"cam0/000007.tif", "cam1/000007.tif"}) {
    const std::string report = validationReport(dir / f);
    EXPECT_NE(report.find("Validate"), std::string::npos) << report;
    EXPECT_NE(report.find(": OK"), std::string::npos) << f << ":\n" << report;
    EXPECT_EQ(report.find("Warning"), std::string::npos) << f << ":\n" << report;
    const nlohmann::json t = tags(dir / f);
    EXPECT_EQ(t.value("IFD0:XResolution", 0.0), 1.0) << t.dump(1);
    EXPECT_EQ(t.value("IFD0:YResolution", 0.0), 1.0);
    EXPECT_EQ(t.value("IFD0:ResolutionUnit", 0), 1);
    EXPECT_FALSE(t.contains("GPS:GPSLatitude")) << "no pose: no GPS IFD";
    EXPECT_EQ(t.value("ExifIFD:DateTimeOriginal", std::string()), "2026:12:21 23:59:58");
  }
}

TEST_F(TiffMetadataTest, EveryTagReadsBackAndValidates) {
  StorageOptions o;
  o.frameTags[0] = fullTags(0);
  o.frameTags[1] = fullTags(1);
  SetPose pose;
  pose.latDeg = 47.397742123456;
  pose.lonDeg = 8.545594987654;
  pose.altMslM = 488.123;
  pose.altAglM = 80.5;
  pose.rollDeg = -1.25;
  pose.pitchDeg = 2.5;
  pose.yawDeg = 123.456789;
  std::vector<cv::Mat> images;
  const fs::path dir = writeSet(o, pose, kCaptureUtcNs, CV_16UC1, &images);
  for (int c = 0; c < 2; ++c) {
    const fs::path file = dir / ("cam" + std::to_string(c)) / "000007.tif";
    const std::string report = validationReport(file);
    EXPECT_NE(report.find(": OK"), std::string::npos) << file << ":\n" << report;
    EXPECT_EQ(report.find("Warning"), std::string::npos) << file << ":\n" << report;

    const nlohmann::json t = tags(file);
    SCOPED_TRACE(t.dump(1));
    EXPECT_EQ(t.value("IFD0:Make", std::string()), "Example Optics");
    EXPECT_EQ(t.value("IFD0:Model", std::string()), "NIR-1280");
    EXPECT_EQ(t.value("ExifIFD:ExifVersion", std::string()), "0232");
    EXPECT_EQ(t.value("ExifIFD:DateTimeOriginal", std::string()), "2026:12:21 23:59:58");
    // exiftool -n gives the digits as a number
    EXPECT_EQ(t.value("ExifIFD:SubSecTimeOriginal", 0), 123456);
    EXPECT_EQ(t.value("ExifIFD:OffsetTimeOriginal", std::string()), "+00:00");
    EXPECT_EQ(t.value("Composite:SubSecDateTimeOriginal", std::string()),
              "2026:12:21 23:59:58.123456+00:00");
    EXPECT_NEAR(t.value("ExifIFD:FocalLength", 0.0), 8.0, 1e-4);
    EXPECT_NEAR(t.value("ExifIFD:FocalPlaneXResolution", 0.0), 10000.0 / 4.8, 1e-3);
    EXPECT_NEAR(t.value("ExifIFD:FocalPlaneYResolution", 0.0), 10000.0 / 4.8 * 1.001, 1e-3);
    EXPECT_EQ(t.value("ExifIFD:FocalPlaneResolutionUnit", 0), 3);  // cm

    EXPECT_EQ(t.value("GPS:GPSVersionID", std::string()), "2 3 0 0");
    EXPECT_EQ(t.value("GPS:GPSLatitudeRef", std::string()), "N");
    EXPECT_EQ(t.value("GPS:GPSLongitudeRef", std::string()), "E");
    EXPECT_NEAR(t.value("GPS:GPSLatitude", 0.0), pose.latDeg, 1e-9);
    EXPECT_NEAR(t.value("GPS:GPSLongitude", 0.0), pose.lonDeg, 1e-9);
    EXPECT_NEAR(t.value("Composite:GPSLatitude", 0.0), pose.latDeg, 1e-9);
    EXPECT_NEAR(t.value("Composite:GPSLongitude", 0.0), pose.lonDeg, 1e-9);
    EXPECT_EQ(t.value("GPS:GPSAltitudeRef", -1), 0);
    EXPECT_NEAR(t.value("GPS:GPSAltitude", 0.0), 488.123, 1e-9);
    EXPECT_EQ(t.value("GPS:GPSDateStamp", std::string()), "2026:12:21");
    EXPECT_EQ(t.value("GPS:GPSTimeStamp", std::string()), "23:59:58.123457");
    EXPECT_EQ(t.value("GPS:GPSMapDatum", std::string()), "WGS-84");
    EXPECT_EQ(t.value("GPS:GPSProcessingMethod", std::string()), "GPS");

    EXPECT_EQ(t.value("XMP-Camera:BandName", std::string()), c == 0 ? "NIR850" : "NIR940");
    EXPECT_EQ(t.value("XMP-Camera:CentralWavelength", 0.0), c == 0 ? 850.0 : 940.0);
    EXPECT_EQ(t.value("XMP-Camera:RigName", std::string()), "alignd-test-rig");
    EXPECT_EQ(t.value("XMP-Camera:RigCameraIndex", -1), c);
    EXPECT_NEAR(t.value("XMP-Camera:Roll", 0.0), -1.25, 1e-6);
    EXPECT_NEAR(t.value("XMP-Camera:Pitch", 0.0), 2.5, 1e-6);
    EXPECT_NEAR(t.value("XMP-Camera:Yaw", 0.0), 123.456789, 1e-6);

    // The image is the frame, untouched by what precedes it in the file.
    const cv::Mat back = cv::imread(file.string(), cv::IMREAD_UNCHANGED);
    ASSERT_FALSE(back.empty()) << file;
    EXPECT_EQ(cv::norm(back, images[static_cast<std::size_t>(c)], cv::NORM_INF), 0.0);
  }
}

TEST_F(TiffMetadataTest, SouthWestAndBelowSeaLevel) {
  StorageOptions o;
  o.frameTags[0] = fullTags(0);
  SetPose pose;
  pose.latDeg = -33.856784;
  pose.lonDeg = -70.000000049;  // 49 nano-degrees past a whole degree
  pose.altMslM = -12.5;
  const fs::path file = writeSet(o, pose, kCaptureUtcNs) / "cam0" / "000007.tif";
  const nlohmann::json t = tags(file);
  SCOPED_TRACE(t.dump(1));
  EXPECT_EQ(t.value("GPS:GPSLatitudeRef", std::string()), "S");
  EXPECT_EQ(t.value("GPS:GPSLongitudeRef", std::string()), "W");
  EXPECT_NEAR(t.value("Composite:GPSLatitude", 0.0), pose.latDeg, 1e-9);
  EXPECT_NEAR(t.value("Composite:GPSLongitude", 0.0), pose.lonDeg, 1e-9);
  EXPECT_EQ(t.value("GPS:GPSAltitudeRef", -1), 1);
  EXPECT_NEAR(t.value("Composite:GPSAltitude", 0.0), -12.5, 1e-9);
  EXPECT_FALSE(t.contains("XMP-Camera:Roll")) << "no attitude: none written";
  const std::string report = validationReport(file);
  EXPECT_EQ(report.find("Warning"), std::string::npos) << report;
}

// Compression 8 (Adobe Deflate) and 50000 (zstd) are outside baseline TIFF's
// list, which exiftool's validation checks against (and 50000 is unknown to
// exiftool 12.57: a second, minor warning); everything else validates.
TEST_F(TiffMetadataTest, CompressedFilesWarnOnlyAboutTheCompression) {
  for (TiffCodec codec : {TiffCodec::kDeflate, TiffCodec::kZstd}) {
    StorageOptions o;
    o.tiffCodec = codec;
    o.frameTags[0] = fullTags(0);
    SetPose pose;
    pose.latDeg = 10.0;
    pose.lonDeg = 20.0;
    const fs::path file = writeSet(o, pose, kCaptureUtcNs) / "cam0" / "000007.tif";
    const std::string report = validationReport(file);
    SCOPED_TRACE(report);
    const nlohmann::json t = tags(file);
    EXPECT_NEAR(t.value("Composite:GPSLatitude", 0.0), 10.0, 1e-12);
    EXPECT_EQ(t.value("XMP-Camera:BandName", std::string()), "NIR850");
    std::size_t warnings = 0;
    std::istringstream lines(report);
    for (std::string line; std::getline(lines, line);) {
      if (line.rfind("Warning", 0) != 0) continue;
      ++warnings;
      EXPECT_NE(line.find("Compression"), std::string::npos) << line;
    }
    EXPECT_LE(warnings, 2u) << toString(codec);
  }
}

}  // namespace
}  // namespace alignd
