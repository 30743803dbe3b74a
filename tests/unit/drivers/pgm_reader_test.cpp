// The hand-written PGM reader of replay: binary PGM read exactly as OpenCV's
// decoder reads it, header comments, and what it leaves to the decoder module
// or refuses (with the reason), on real files.

#include "drivers/replay/pgm_reader.h"

#include <cstdint>
#include <filesystem>
#include <fstream>
#include <string>

#include <gtest/gtest.h>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

namespace alignd {
namespace {

namespace fs = std::filesystem;

class PgmReaderTest : public ::testing::Test {
 protected:
  void SetUp() override {
    std::string tmpl = (fs::temp_directory_path() / "alignd_pgm_XXXXXX").string();
    ASSERT_NE(mkdtemp(tmpl.data()), nullptr);
    dir_ = tmpl;
  }
  void TearDown() override { fs::remove_all(dir_); }

  fs::path write(const std::string& name, const std::string& bytes) {
    const fs::path p = dir_ / name;
    std::ofstream(p, std::ios::binary) << bytes;
    return p;
  }

  fs::path dir_;
};

TEST_F(PgmReaderTest, ReadsWhatOpenCvWritesBitExactly) {
  for (int type : {CV_8UC1, CV_16UC1}) {
    cv::Mat img(23, 31, type);
    cv::RNG rng(5);
    rng.fill(img, cv::RNG::UNIFORM, 0, type == CV_16UC1 ? 65536 : 256);
    const fs::path p = dir_ / "f.pgm";
    ASSERT_TRUE(cv::imwrite(p.string(), img));
    PgmReader r;
    ASSERT_EQ(r.open(p.c_str()), PgmReader::Kind::kPgm) << r.error();
    EXPECT_EQ(r.width(), 31);
    EXPECT_EQ(r.height(), 23);
    EXPECT_EQ(r.cvType(), type);
    cv::Mat back(23, 31, type);
    ASSERT_TRUE(r.readInto(back)) << r.error();
    EXPECT_EQ(cv::norm(back, img, cv::NORM_INF), 0.0);
    EXPECT_EQ(cv::norm(back, cv::imread(p.string(), cv::IMREAD_UNCHANGED), cv::NORM_INF), 0.0);
  }
}

TEST_F(PgmReaderTest, CommentsInTheHeaderAreSkipped) {
  const std::string pixels = {'\x01', '\x02', '\x03', '\x04', '\x05', '\x06'};
  const fs::path p =
      write("c.pgm", "P5\n# made by hand\n3 # width\n2\n#maxval next\n255\n" + pixels);
  PgmReader r;
  ASSERT_EQ(r.open(p.c_str()), PgmReader::Kind::kPgm) << r.error();
  cv::Mat back(2, 3, CV_8UC1);
  ASSERT_TRUE(r.readInto(back)) << r.error();
  EXPECT_EQ(back.at<std::uint8_t>(0, 0), 1);
  EXPECT_EQ(back.at<std::uint8_t>(1, 2), 6);
  EXPECT_EQ(cv::norm(back, cv::imread(p.string(), cv::IMREAD_UNCHANGED), cv::NORM_INF), 0.0);
}

TEST_F(PgmReaderTest, ShortPixelDataIsTruncatedWithTheByteCount) {
  const fs::path p = write("t.pgm", "P5 4 4 255\n" + std::string(10, '\x7f'));
  PgmReader r;
  ASSERT_EQ(r.open(p.c_str()), PgmReader::Kind::kPgm);
  cv::Mat back(4, 4, CV_8UC1);
  EXPECT_FALSE(r.readInto(back));
  EXPECT_NE(r.error().find("truncated (10 of 16 pixel bytes)"), std::string::npos) << r.error();
}

TEST_F(PgmReaderTest, MalformedHeadersAreBadWithAReason) {
  PgmReader r;
  EXPECT_EQ(r.open(write("h1.pgm", "P5\n12").c_str()), PgmReader::Kind::kBad);
  EXPECT_NE(r.error().find("truncated"), std::string::npos) << r.error();
  EXPECT_EQ(r.open(write("h2.pgm", "P5\nwide 3 255\n").c_str()), PgmReader::Kind::kBad);
  EXPECT_NE(r.error().find("field 1 is not a number"), std::string::npos) << r.error();
  EXPECT_EQ(r.open(write("h3.pgm", "P5 0 3 255\n").c_str()), PgmReader::Kind::kBad);
  EXPECT_NE(r.error().find("out of range"), std::string::npos) << r.error();
  EXPECT_EQ(r.open((dir_ / "missing.pgm").c_str()), PgmReader::Kind::kBad);
  EXPECT_NE(r.error().find("cannot be opened"), std::string::npos) << r.error();
}

TEST_F(PgmReaderTest, OtherNetpbmAndOtherFormatsAreLeftToTheDecoder) {
  PgmReader r;
  EXPECT_EQ(r.open(write("a.pgm", "P2\n2 1\n255\n1 2\n").c_str()), PgmReader::Kind::kOtherPnm);
  EXPECT_EQ(r.open(write("c.ppm", "P6\n1 1\n255\n\x01\x02\x03").c_str()),
            PgmReader::Kind::kOtherPnm);
  EXPECT_EQ(r.open(write("m.pgm", "P5\n1 1\n4095\n\x01\x02").c_str()), PgmReader::Kind::kOtherPnm);
  EXPECT_EQ(r.open(write("x.png", "\x89PNG\r\n\x1a\n....").c_str()), PgmReader::Kind::kNotPnm);
  EXPECT_EQ(r.open(write("e.pgm", "").c_str()), PgmReader::Kind::kNotPnm);
}

}  // namespace
}  // namespace alignd
