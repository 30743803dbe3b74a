#include "daemon/align/calibration.h"

#include <fstream>
#include <functional>
#include <limits>
#include <random>
#include <string>
#include <variant>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>

#include "tests/unit/align/test_rig.h"

namespace alignd {
namespace {

using test::expectSameRig;
using test::makeRig;
using test::TempDir;

// The top-level keys of a calibration file, in order, as the test writes them
// with cv::FileStorage (so the files are what OpenCV itself produces).
using Value = std::variant<cv::Mat, int, cv::Size, std::string>;
struct Entries {
  std::vector<std::pair<std::string, Value>> list;

  void set(const std::string& name, Value v) {
    for (auto& [n, value] : list) {
      if (n == name) {
        value = std::move(v);
        return;
      }
    }
    list.emplace_back(name, std::move(v));
  }
  void erase(const std::string& name) {
    std::erase_if(list, [&](const auto& e) { return e.first == name; });
  }
  void rename(const std::string& from, const std::string& to) {
    for (auto& e : list) {
      if (e.first == from) e.first = to;
    }
  }
  cv::Mat& mat(const std::string& name) {
    for (auto& [n, value] : list) {
      if (n == name) return std::get<cv::Mat>(value);
    }
    throw std::runtime_error("no entry " + name);
  }
};

Entries entriesFor(const RigCalibration& c) {
  Entries e;
  e.set("image_width", c.imageSize.width);
  e.set("image_height", c.imageSize.height);
  for (int i = 0; i < c.cameraCount(); ++i) {
    const std::string k = std::to_string(i + 1);
    e.set("M" + k, cv::Mat(c.cameras[i].K).clone());
    e.set("D" + k, c.cameras[i].D.clone());
    if (i == 1) {
      e.set("R", cv::Mat(c.R[1]).clone());
      e.set("T", cv::Mat(c.T[1]).clone());
    } else if (i > 1) {
      e.set("R_1" + k, cv::Mat(c.R[i]).clone());
      e.set("T_1" + k, cv::Mat(c.T[i]).clone());
    }
  }
  return e;
}

void write(const std::string& path, const Entries& e) {
  cv::FileStorage fs(path, cv::FileStorage::WRITE);
  ASSERT_TRUE(fs.isOpened()) << path;
  for (const auto& [name, value] : e.list) {
    std::visit([&](const auto& v) { fs << name << v; }, value);
  }
}

// ---- accepted forms -------------------------------------------------------

TEST(CalibrationLoad, YamlOneFileWithMNames) {
  TempDir dir;
  const RigCalibration rig = makeRig();
  write(dir.file("cal.yml"), entriesFor(rig));
  Result<RigCalibration> loaded = loadCalibration(dir.file("cal.yml"));
  ASSERT_TRUE(loaded) << loaded.message();
  expectSameRig(loaded.value(), rig);
  EXPECT_EQ(loaded->source, dir.file("cal.yml"));
}

TEST(CalibrationLoad, YamlWithKNames) {
  TempDir dir;
  const RigCalibration rig = makeRig();
  Entries e = entriesFor(rig);
  e.rename("M1", "K1");
  e.rename("M2", "K2");
  write(dir.file("cal.yaml"), e);
  Result<RigCalibration> loaded = loadCalibration(dir.file("cal.yaml"));
  ASSERT_TRUE(loaded) << loaded.message();
  expectSameRig(loaded.value(), rig);
}

TEST(CalibrationLoad, Xml) {
  TempDir dir;
  const RigCalibration rig = makeRig();
  write(dir.file("cal.xml"), entriesFor(rig));
  Result<RigCalibration> loaded = loadCalibration(dir.file("cal.xml"));
  ASSERT_TRUE(loaded) << loaded.message();
  expectSameRig(loaded.value(), rig);
}

// OpenCV's stereo_calib sample: intrinsics.yml (M1 D1 M2 D2) and
// extrinsics.yml (R T R1 R2 P1 P2 Q). The sample writes no image size, so a
// usable pair carries one added by hand (here in the extrinsics).
TEST(CalibrationLoad, StereoCalibSampleTwoFiles) {
  TempDir dir;
  const RigCalibration rig = makeRig();
  Entries intr;
  for (const char* k : {"M1", "D1", "M2", "D2"}) {
    intr.set(k, entriesFor(rig).mat(k));
  }
  write(dir.file("intrinsics.yml"), intr);
  cv::Mat R1, R2, P1, P2, Q;
  cv::stereoRectify(cv::Mat(rig.cameras[0].K), rig.cameras[0].D, cv::Mat(rig.cameras[1].K),
                    rig.cameras[1].D, rig.imageSize, cv::Mat(rig.R[1]), cv::Mat(rig.T[1]), R1, R2,
                    P1, P2, Q, cv::CALIB_ZERO_DISPARITY, -1, rig.imageSize);
  Entries extr;
  extr.set("R", cv::Mat(rig.R[1]));
  extr.set("T", cv::Mat(rig.T[1]));
  extr.set("R1", R1);
  extr.set("R2", R2);
  extr.set("P1", P1);
  extr.set("P2", P2);
  extr.set("Q", Q);
  write(dir.file("extrinsics_nosize.yml"), extr);
  extr.set("image_width", rig.imageSize.width);
  extr.set("image_height", rig.imageSize.height);
  write(dir.file("extrinsics.yml"), extr);

  Result<RigCalibration> loaded =
      loadCalibration(dir.file("intrinsics.yml"), dir.file("extrinsics.yml"));
  ASSERT_TRUE(loaded) << loaded.message();
  expectSameRig(loaded.value(), rig);

  // As the sample writes them: rejected, and the message says what to add.
  Result<RigCalibration> bare =
      loadCalibration(dir.file("intrinsics.yml"), dir.file("extrinsics_nosize.yml"));
  ASSERT_FALSE(bare);
  EXPECT_NE(bare.message().find("field 'image_width'"), std::string::npos) << bare.message();
  EXPECT_NE(bare.message().find("add image_width and image_height"), std::string::npos);

  // A field missing from the extrinsics is reported against that file.
  extr.erase("T");
  write(dir.file("extrinsics_not.yml"), extr);
  Result<RigCalibration> noT =
      loadCalibration(dir.file("intrinsics.yml"), dir.file("extrinsics_not.yml"));
  ASSERT_FALSE(noT);
  EXPECT_NE(noT.message().find("'" + dir.file("extrinsics_not.yml") + "': field 'T': missing"),
            std::string::npos)
      << noT.message();
}

TEST(CalibrationLoad, ImageSizeForms) {
  TempDir dir;
  const RigCalibration rig = makeRig();
  Entries e = entriesFor(rig);
  e.erase("image_width");
  e.erase("image_height");

  e.set("imageSize", rig.imageSize);  // FileStorage writes a cv::Size as [w, h]
  write(dir.file("size.yml"), e);
  Result<RigCalibration> a = loadCalibration(dir.file("size.yml"));
  ASSERT_TRUE(a) << a.message();
  expectSameRig(a.value(), rig);

  // Written by hand: a flow sequence, and a width/height map.
  e.erase("imageSize");
  write(dir.file("seq.yml"), e);
  write(dir.file("map.yml"), e);
  std::ofstream(dir.file("seq.yml"), std::ios::app)
      << "imageSize: [ " << rig.imageSize.width << ", " << rig.imageSize.height << " ]\n";
  std::ofstream(dir.file("map.yml"), std::ios::app)
      << "image_size: { width: " << rig.imageSize.width << ", height: " << rig.imageSize.height
      << " }\n";
  for (const char* name : {"seq.yml", "map.yml"}) {
    SCOPED_TRACE(name);
    Result<RigCalibration> b = loadCalibration(dir.file(name));
    ASSERT_TRUE(b) << b.message();
    expectSameRig(b.value(), rig);
  }
}

TEST(CalibrationLoad, RodriguesRotationAndVectorShapes) {
  TempDir dir;
  const RigCalibration rig = makeRig(3);
  Entries e = entriesFor(rig);
  cv::Mat rvec;
  cv::Rodrigues(cv::Mat(rig.R[1]), rvec);  // 3x1
  e.set("R", rvec);
  cv::Mat rvec13;
  cv::Rodrigues(cv::Mat(rig.R[2]), rvec13);
  e.set("R_13", rvec13.t());          // 1x3 works too
  e.set("T", cv::Mat(rig.T[1]).t());  // 1x3
  e.set("D1", rig.cameras[0].D.t());  // 5x1
  write(dir.file("rodrigues.yml"), e);
  Result<RigCalibration> loaded = loadCalibration(dir.file("rodrigues.yml"));
  ASSERT_TRUE(loaded) << loaded.message();
  expectSameRig(loaded.value(), rig, 1e-12);
  EXPECT_EQ(loaded->cameras[0].D.rows, 1);
  EXPECT_EQ(loaded->cameras[0].D.cols, 5);
}

TEST(CalibrationLoad, ThreeCameras) {
  TempDir dir;
  const RigCalibration rig = makeRig(3);
  write(dir.file("rig3.yml"), entriesFor(rig));
  Result<RigCalibration> loaded = loadCalibration(dir.file("rig3.yml"));
  ASSERT_TRUE(loaded) << loaded.message();
  ASSERT_EQ(loaded->cameraCount(), 3);
  expectSameRig(loaded.value(), rig);
  EXPECT_EQ(loaded->cameras[2].D.cols, 4);
}

TEST(CalibrationLoad, DistortionLengths) {
  TempDir dir;
  for (int n : {4, 5, 8, 12, 14}) {
    SCOPED_TRACE(n);
    RigCalibration rig = makeRig();
    cv::Mat d = cv::Mat::zeros(1, n, CV_64F);
    d.at<double>(0) = -0.1;
    rig.cameras[1].D = d;
    write(dir.file("d.yml"), entriesFor(rig));
    Result<RigCalibration> loaded = loadCalibration(dir.file("d.yml"));
    ASSERT_TRUE(loaded) << loaded.message();
    expectSameRig(loaded.value(), rig);
  }
}

// ---- rejected files ---------------------------------------------------------

struct BadCase {
  std::string what;
  int cameras;
  std::function<void(Entries&)> mutate;
  std::vector<std::string> expected;  // substrings of the message
};

TEST(CalibrationLoad, RejectsEachClassOfBadFieldNamingIt) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double inf = std::numeric_limits<double>::infinity();
  const std::vector<BadCase> cases = {
      {"missing M2", 2, [](Entries& e) { e.erase("M2"); }, {"field 'M2': missing"}},
      {"missing D1", 2, [](Entries& e) { e.erase("D1"); }, {"field 'D1': missing"}},
      {"missing R", 2, [](Entries& e) { e.erase("R"); }, {"field 'R': missing"}},
      {"missing T", 2, [](Entries& e) { e.erase("T"); }, {"field 'T': missing"}},
      {"missing T_13", 3, [](Entries& e) { e.erase("T_13"); }, {"field 'T_13': missing"}},
      {"M2 3x2",
       2,
       [](Entries& e) { e.set("M2", e.mat("M2").colRange(0, 2).clone()); },
       {"field 'M2': expected a 3x3 matrix, got 3x2"}},
      {"D1 of 7",
       2,
       [](Entries& e) { e.set("D1", cv::Mat::zeros(1, 7, CV_64F)); },
       {"field 'D1'", "N in {4, 5, 8, 12, 14}", "got 1x7"}},
      {"D2 2x5",
       2,
       [](Entries& e) { e.set("D2", cv::Mat::zeros(2, 5, CV_64F)); },
       {"field 'D2'", "got 2x5"}},
      {"T 2x1",
       2,
       [](Entries& e) { e.set("T", cv::Mat::zeros(2, 1, CV_64F)); },
       {"field 'T': expected a 3x1 or 1x3 vector, got 2x1"}},
      {"R 2x2",
       2,
       [](Entries& e) { e.set("R", cv::Mat::eye(2, 2, CV_64F)); },
       {"field 'R'", "got 2x2"}},
      {"M1 as text",
       2,
       [](Entries& e) { e.set("M1", std::string("identity")); },
       {"field 'M1'", "expected a matrix"}},
      {"NaN in M1",
       2,
       [nan](Entries& e) { e.mat("M1").at<double>(0, 2) = nan; },
       {"field 'M1'", "NaN or Inf"}},
      {"Inf in D2",
       2,
       [inf](Entries& e) { e.mat("D2").at<double>(0, 0) = inf; },
       {"field 'D2'", "NaN or Inf"}},
      {"NaN in T",
       2,
       [nan](Entries& e) { e.mat("T").at<double>(1) = nan; },
       {"field 'T'", "NaN or Inf"}},
      {"zero fx",
       2,
       [](Entries& e) { e.mat("M1").at<double>(0, 0) = 0.0; },
       {"field 'M1'", "non-positive focal length"}},
      {"negative fy",
       2,
       [](Entries& e) { e.mat("M2").at<double>(1, 1) = -800.0; },
       {"field 'M2'", "non-positive focal length"}},
      {"principal point far away",
       2,
       [](Entries& e) { e.mat("M1").at<double>(0, 2) = 5000.0; },
       {"field 'M1'", "principal point"}},
      {"R scaled", 2, [](Entries& e) { e.mat("R") *= 1.01; }, {"field 'R'", "not a rotation"}},
      {"R reflection",
       2,
       [](Entries& e) { e.mat("R").col(2) *= -1.0; },
       {"field 'R'", "not a rotation", "det"}},
      {"R_13 sheared",
       3,
       [](Entries& e) { e.mat("R_13").at<double>(0, 1) += 0.01; },
       {"field 'R_13'", "not a rotation"}},
      {"no image size",
       2,
       [](Entries& e) {
         e.erase("image_width");
         e.erase("image_height");
       },
       {"field 'image_width': missing"}},
      {"no image_height",
       2,
       [](Entries& e) { e.erase("image_height"); },
       {"field 'image_height': missing"}},
      {"zero image width",
       2,
       [](Entries& e) { e.set("image_width", 0); },
       {"field 'image_width'", "positive integer"}},
      {"imageSize of 3",
       2,
       [](Entries& e) {
         e.erase("image_width");
         e.erase("image_height");
         e.set("imageSize", cv::Mat((cv::Mat_<int>(1, 3) << 640, 512, 3)));
       },
       {"field 'imageSize'"}},
      {"zero baseline",
       2,
       [](Entries& e) { e.set("T", cv::Mat::zeros(3, 1, CV_64F)); },
       {"field 'T'", "zero baseline"}},
  };
  TempDir dir;
  for (const BadCase& c : cases) {
    SCOPED_TRACE(c.what);
    Entries e = entriesFor(makeRig(c.cameras));
    c.mutate(e);
    const std::string path = dir.file("bad.yml");
    write(path, e);
    Result<RigCalibration> loaded = loadCalibration(path);
    ASSERT_FALSE(loaded);
    EXPECT_EQ(loaded.message().rfind("calibration '" + path + "': ", 0), 0u) << loaded.message();
    for (const std::string& s : c.expected) {
      EXPECT_NE(loaded.message().find(s), std::string::npos) << loaded.message();
    }
  }
}

TEST(CalibrationLoad, RejectsUnreadableFilesWithoutThrowing) {
  TempDir dir;
  write(dir.file("good.yml"), entriesFor(makeRig()));
  std::string good;
  {
    std::ifstream in(dir.file("good.yml"), std::ios::binary);
    good.assign(std::istreambuf_iterator<char>(in), {});
  }
  ASSERT_GT(good.size(), 200u);

  // Cut at many points: inside a matrix, between keys, inside a number.
  for (std::size_t cut : {good.size() / 5, good.size() / 3, good.size() / 2, good.size() - 40}) {
    SCOPED_TRACE(cut);
    const std::string path = dir.file("truncated.yml");
    std::ofstream(path, std::ios::binary | std::ios::trunc) << good.substr(0, cut);
    Result<RigCalibration> r = Status::error("not loaded");
    EXPECT_NO_THROW(r = loadCalibration(path));
    ASSERT_FALSE(r);
    EXPECT_NE(r.message().find("calibration '" + path + "'"), std::string::npos) << r.message();
  }

  std::mt19937 rng(7);
  std::string garbage(4096, '\0');
  for (char& ch : garbage) ch = static_cast<char>(rng());
  for (const std::string& content : {garbage, std::string("%YAML:1.0\n---\n{{{[[[: :"),
                                     std::string("<?xml version=\"1.0\"?><opencv_storage><M1>"),
                                     std::string(""), std::string("just some text\n")}) {
    const std::string path = dir.file("garbage.yml");
    std::ofstream(path, std::ios::binary | std::ios::trunc) << content;
    Result<RigCalibration> r = Status::error("not loaded");
    EXPECT_NO_THROW(r = loadCalibration(path));
    ASSERT_FALSE(r);
    EXPECT_NE(r.message().find("calibration '" + path + "'"), std::string::npos) << r.message();
  }

  Result<RigCalibration> missing = loadCalibration(dir.file("nope.yml"));
  ASSERT_FALSE(missing);
  EXPECT_NE(missing.message().find("nope.yml': cannot open: no such file"), std::string::npos)
      << missing.message();
  Result<RigCalibration> missing2 = loadCalibration(dir.file("good.yml"), dir.file("nope.yml"));
  ASSERT_FALSE(missing2);
  EXPECT_NE(missing2.message().find("nope.yml"), std::string::npos);
  Result<RigCalibration> directory = loadCalibration(dir.file(""));
  ASSERT_FALSE(directory);
  EXPECT_NE(directory.message().find("is a directory"), std::string::npos);
}

// ---- validation and saving --------------------------------------------------

TEST(CalibrationValidate, ChecksAnInMemoryRig) {
  EXPECT_TRUE(validateCalibration(makeRig()));
  EXPECT_TRUE(validateCalibration(makeRig(3)));

  RigCalibration one = makeRig();
  one.cameras.resize(1);
  one.R.resize(1);
  one.T.resize(1);
  Status s = validateCalibration(one);
  ASSERT_FALSE(s);
  EXPECT_NE(s.message().find("expected 2.."), std::string::npos) << s.message();

  RigCalibration ref = makeRig();
  ref.R[0] = test::rodrigues(0.1, 0, 0);
  EXPECT_FALSE(validateCalibration(ref));

  RigCalibration skew = makeRig(3);
  skew.R[2] = skew.R[2] * 1.001;
  s = validateCalibration(skew);
  ASSERT_FALSE(s);
  EXPECT_NE(s.message().find("calibration 'synthetic': field 'R_13': not a rotation"),
            std::string::npos)
      << s.message();

  RigCalibration size = makeRig();
  size.imageSize = {0, 512};
  EXPECT_FALSE(validateCalibration(size));

  RigCalibration mismatch = makeRig();
  mismatch.T.pop_back();
  EXPECT_FALSE(validateCalibration(mismatch));
}

TEST(CalibrationSave, RoundTripsYamlAndXml) {
  TempDir dir;
  for (int cameras : {2, 3}) {
    for (const char* name : {"saved.yml", "saved.xml"}) {
      SCOPED_TRACE(std::string(name) + " cameras " + std::to_string(cameras));
      const RigCalibration rig = makeRig(cameras, {1280, 1024});
      ASSERT_TRUE(saveCalibration(rig, dir.file(name)));
      Result<RigCalibration> loaded = loadCalibration(dir.file(name));
      ASSERT_TRUE(loaded) << loaded.message();
      expectSameRig(loaded.value(), rig, 0.0);  // exact: FileStorage writes 17 digits
    }
  }
  // No temporary left behind.
  int files = 0;
  for (const auto& entry : std::filesystem::directory_iterator(dir.file(""))) {
    (void)entry;
    ++files;
  }
  EXPECT_EQ(files, 2);
}

TEST(CalibrationSave, RefusesInvalidRigAndUnwritablePath) {
  TempDir dir;
  RigCalibration bad = makeRig();
  bad.T[1] = cv::Vec3d(0, 0, 0);
  Status s = saveCalibration(bad, dir.file("bad.yml"));
  ASSERT_FALSE(s);
  EXPECT_NE(s.message().find("zero baseline"), std::string::npos) << s.message();
  EXPECT_FALSE(std::filesystem::exists(dir.file("bad.yml")));

  s = saveCalibration(makeRig(), dir.file("no/such/dir/cal.yml"));
  ASSERT_FALSE(s);
  EXPECT_NE(s.message().find("cal.yml"), std::string::npos) << s.message();
}

}  // namespace
}  // namespace alignd
