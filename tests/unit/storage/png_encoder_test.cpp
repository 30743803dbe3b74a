// PNG through libpng (PngEncoder): what it writes decodes with OpenCV's own
// decoder bit for bit (8 and 16 bit mono, BGR), strided images, every level;
// the 16-bit samples are big-endian in the file; libpng's and zlib's state
// comes from the encoder's arena from the second image of a size on; a
// libpng error is reported and leaves the encoder usable; the session writer
// turns one into a write error that leaves no file behind.

#include "daemon/storage/png_encoder.h"

#include <algorithm>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "daemon/core/frame_pool.h"
#include "daemon/storage/session_writer.h"

namespace alignd {
namespace {

namespace fs = std::filesystem;

cv::Mat noise(cv::Size size, int type, int seed) {
  cv::Mat m(size, type);
  cv::RNG rng(static_cast<std::uint64_t>(seed) * 31 + 7);
  rng.fill(m, cv::RNG::UNIFORM, 0, CV_MAT_DEPTH(type) == CV_16U ? 65536 : 256);
  return m;
}

cv::Mat decode(const PngEncoder& enc, int flags = cv::IMREAD_UNCHANGED) {
  const cv::Mat bytes(1, static_cast<int>(enc.size()), CV_8UC1,
                      const_cast<std::uint8_t*>(enc.data()));
  return cv::imdecode(bytes, flags);
}

struct PngCase {
  int type;
  int level;
};

class PngRoundTrip : public ::testing::TestWithParam<PngCase> {};

TEST_P(PngRoundTrip, DecodesWithOpenCvBitExactly) {
  const PngCase c = GetParam();
  PngEncoder enc;
  for (int seed = 0; seed < 3; ++seed) {  // the buffer is reused across images
    const cv::Mat img = noise({67, 41}, c.type, seed);
    const cv::Mat before = img.clone();
    ASSERT_TRUE(enc.encode(img, c.level)) << enc.error();
    EXPECT_TRUE(enc.error().empty());
    const cv::Mat back = decode(enc);
    ASSERT_FALSE(back.empty());
    ASSERT_EQ(back.type(), c.type);
    ASSERT_EQ(back.size(), img.size());
    EXPECT_EQ(cv::norm(back, img, cv::NORM_INF), 0.0) << "seed " << seed;
    EXPECT_EQ(cv::norm(img, before, cv::NORM_INF), 0.0) << "the image is left as it was";
  }
}

INSTANTIATE_TEST_SUITE_P(Types, PngRoundTrip,
                         ::testing::Values(PngCase{CV_8UC1, 0}, PngCase{CV_8UC1, 1},
                                           PngCase{CV_8UC1, 9}, PngCase{CV_16UC1, 0},
                                           PngCase{CV_16UC1, 1}, PngCase{CV_16UC1, 6},
                                           PngCase{CV_8UC3, 1}),
                         [](const auto& p) {
                           return std::string(p.param.type == CV_8UC1    ? "mono8"
                                              : p.param.type == CV_16UC1 ? "mono16"
                                                                         : "bgr8") +
                                  "_level" + std::to_string(p.param.level);
                         });

TEST(PngEncoder, SixteenBitSamplesAreBigEndianInTheFile) {
  // One pixel at level 0: zlib stores the row as it is, and every PNG filter
  // leaves the first pixel of the first row unchanged, so the file holds the
  // sample's bytes verbatim.
  const cv::Mat img(1, 1, CV_16UC1, cv::Scalar(0xA0B1));
  PngEncoder enc;
  ASSERT_TRUE(enc.encode(img, 0)) << enc.error();
  ASSERT_GT(enc.size(), 33u);
  const std::uint8_t* p = enc.data();
  const std::uint8_t signature[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1A, '\n'};
  EXPECT_TRUE(std::equal(signature, signature + 8, p));
  EXPECT_EQ(std::string(reinterpret_cast<const char*>(p + 12), 4), "IHDR");
  EXPECT_EQ(p[24], 16) << "bit depth";
  EXPECT_EQ(p[25], 0) << "colour type grey";
  const std::vector<std::uint8_t> file(p, p + enc.size());
  const std::vector<std::uint8_t> bigEndian = {0xA0, 0xB1};
  EXPECT_NE(std::search(file.begin() + 33, file.end(), bigEndian.begin(), bigEndian.end()),
            file.end())
      << "the sample most significant byte first";
  const cv::Mat back = decode(enc);
  ASSERT_EQ(back.type(), CV_16UC1);
  EXPECT_EQ(back.at<std::uint16_t>(0, 0), 0xA0B1);
}

TEST(PngEncoder, StridedRegionsEncodeTheirOwnPixels) {
  const cv::Mat big = noise({100, 60}, CV_16UC1, 4);
  const cv::Mat roi = big(cv::Rect(7, 5, 33, 21));
  ASSERT_FALSE(roi.isContinuous());
  PngEncoder enc;
  ASSERT_TRUE(enc.encode(roi, 1)) << enc.error();
  const cv::Mat back = decode(enc);
  ASSERT_EQ(back.size(), roi.size());
  EXPECT_EQ(cv::norm(back, roi, cv::NORM_INF), 0.0);
}

TEST(PngEncoder, BgrIsWrittenAsRgbAndReadBackAsBgr) {
  cv::Mat bgr(2, 1, CV_8UC3);
  bgr.at<cv::Vec3b>(0, 0) = {10, 20, 30};  // B, G, R
  bgr.at<cv::Vec3b>(1, 0) = {200, 0, 100};
  PngEncoder enc;
  ASSERT_TRUE(enc.encode(bgr, 1)) << enc.error();
  EXPECT_EQ(enc.data()[25], 2) << "colour type RGB";
  const cv::Mat back = decode(enc, cv::IMREAD_COLOR);
  ASSERT_EQ(back.type(), CV_8UC3);
  EXPECT_EQ(back.at<cv::Vec3b>(0, 0), cv::Vec3b(10, 20, 30));
  EXPECT_EQ(back.at<cv::Vec3b>(1, 0), cv::Vec3b(200, 0, 100));
}

TEST(PngEncoder, UnsupportedImagesAndLevelsAreRefusedWithAReason) {
  PngEncoder enc;
  EXPECT_FALSE(enc.encode(cv::Mat(), 1));
  EXPECT_NE(enc.error().find("unsupported"), std::string::npos) << enc.error();
  EXPECT_FALSE(enc.encode(cv::Mat(4, 4, CV_32FC1, cv::Scalar(0)), 1));
  EXPECT_NE(enc.error().find("unsupported"), std::string::npos) << enc.error();
  EXPECT_FALSE(enc.encode(cv::Mat(4, 4, CV_8UC1, cv::Scalar(0)), 10));
  EXPECT_NE(enc.error().find("level 10"), std::string::npos) << enc.error();
}

// libpng refuses (png_error -> longjmp) an image wider than its user limit of
// 1,000,000 pixels: the error comes back as a message and the encoder works on.
TEST(PngEncoder, LibpngStateComesFromTheArenaFromTheSecondImageOfASizeOn) {
  PngEncoder enc;
  for (const int level : {1, 6}) {
    for (const cv::Size size : {cv::Size(320, 256), cv::Size(640, 512)}) {
      for (int image = 0; image < 3; ++image) {
        const cv::Mat img = noise(size, CV_8UC1, image);
        ASSERT_TRUE(enc.encode(img, level)) << enc.error();
        EXPECT_EQ(cv::norm(decode(enc), img, cv::NORM_INF), 0.0);
        // zlib's deflate state alone is over 256 KiB at the default memLevel.
        EXPECT_GT(enc.lastImageBytes(), 256u * 1024u);
        const bool first = level == 1 && size == cv::Size(320, 256) && image == 0;
        if (first) {
          EXPECT_GT(enc.lastImageSpills(), 0u) << "no arena before the first image";
        } else if (image > 0) {
          EXPECT_EQ(enc.lastImageSpills(), 0u) << size << " level " << level << " image " << image
                                               << ": " << enc.lastImageBytes() << " bytes";
        }
      }
    }
  }
}

TEST(PngEncoder, ALibpngErrorIsReportedAndTheEncoderStaysUsable) {
  const cv::Mat wide(1, 1'000'001, CV_8UC1, cv::Scalar(7));
  PngEncoder enc;
  EXPECT_FALSE(enc.encode(wide, 1));
  EXPECT_NE(enc.error().find("libpng"), std::string::npos) << enc.error();
  EXPECT_NE(enc.error().find("IHDR"), std::string::npos) << enc.error();
  EXPECT_EQ(enc.size(), 0u);

  const cv::Mat ok = noise({16, 16}, CV_8UC1, 1);
  ASSERT_TRUE(enc.encode(ok, 1)) << enc.error();
  EXPECT_EQ(cv::norm(decode(enc), ok, cv::NORM_INF), 0.0);
}

TEST(PngEncoder, TheWriterTurnsALibpngErrorIntoAWriteErrorAndLeavesNoFile) {
  std::string tmpl = (fs::temp_directory_path() / "alignd_png_XXXXXX").string();
  ASSERT_NE(mkdtemp(tmpl.data()), nullptr);
  const fs::path dir = tmpl;
  {
    const cv::Size size(1'000'001, 1);
    FramePool pool(4, size, CV_8UC1);
    StorageOptions o;
    o.root = dir;
    o.minFreeBytes = 0;
    o.cameras = 2;
    o.format = ImageFormat::kPng;
    auto w = SessionWriter::open(o);
    ASSERT_TRUE(w.isOk()) << w.message();
    FrameSet set;
    set.seq = 3;
    set.cameras = 2;
    for (int i = 0; i < 2; ++i) {
      Frame* f = pool.tryAcquire();
      ASSERT_NE(f, nullptr);
      f->image.setTo(cv::Scalar(i));
      set.frames[static_cast<std::size_t>(i)] = f;
    }
    const Status s = w.value()->write(set);
    ASSERT_FALSE(s.isOk());
    EXPECT_NE(s.message().find("cannot encode PNG"), std::string::npos) << s.message();
    EXPECT_NE(s.message().find("000003.png"), std::string::npos) << s.message();
    EXPECT_NE(s.message().find("libpng"), std::string::npos) << s.message();
    EXPECT_EQ(w.value()->counters().setsNotStored, 1u);
    EXPECT_EQ(w.value()->counters().writeErrors, 1u);
    const fs::path session = w.value()->sessionDir();
    for (int i = 0; i < 2; ++i) pool.release(set.frames[static_cast<std::size_t>(i)]);
    ASSERT_TRUE(w.value()->close().isOk());
    std::vector<std::string> files;
    for (const auto& e : fs::recursive_directory_iterator(session)) {
      if (e.is_regular_file() && e.path().filename() != "index.csv") {
        files.push_back(e.path().string());
      }
    }
    EXPECT_TRUE(files.empty()) << files.front();
    auto rows = readIndex(session / "index.csv");
    ASSERT_TRUE(rows.isOk()) << rows.message();
    EXPECT_TRUE(rows->empty());
  }
  fs::remove_all(dir);
}

}  // namespace
}  // namespace alignd
