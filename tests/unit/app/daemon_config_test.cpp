#include "daemon/app/daemon_config.h"
#include "tests/support/paths.h"

#include <fstream>
#include <string>

#include <gtest/gtest.h>

namespace alignd {
namespace {

const char* kGood = R"(
calibration: cal.yml
cameras:
  - source: replay
    replay: {path: cam0}
  - source: replay
    replay: {path: cam1}
disparity: {mode: altitude, altitude_m: 80}
storage: {root: out, format: tiff}
)";

Result<DaemonConfig> parse(const std::string& text) {
  return parseDaemonConfig(text, "test.yaml", "/base");
}

// Replaces the first occurrence of `from` in the good config.
std::string with(const std::string& from, const std::string& to) {
  std::string s = kGood;
  const auto pos = s.find(from);
  EXPECT_NE(pos, std::string::npos) << from;
  return s.replace(pos, from.size(), to);
}

TEST(DaemonConfig, GoodConfigParsesWithDefaults) {
  auto c = parse(kGood);
  ASSERT_TRUE(c) << c.message();
  EXPECT_EQ(c->calibration, "/base/cal.yml");
  ASSERT_EQ(c->cameras.size(), 2u);
  EXPECT_EQ(c->cameras[1].source, "replay");
  EXPECT_EQ(c->disparity.mode, DisparityConfig::Mode::kAltitude);
  EXPECT_DOUBLE_EQ(c->disparity.altitudeM, 80.0);
  EXPECT_EQ(c->storage.root, "/base/out");
  EXPECT_EQ(c->storage.format, ImageFormat::kTiff);
  EXPECT_EQ(c->storage.cameras, 2);
  EXPECT_EQ(c->pipeline.plumbing.overflow, OverflowPolicy::kBlock);  // all replay
  EXPECT_EQ(c->pipeline.plumbing.workerThreads, 1);
  EXPECT_EQ(c->socketPath, "/run/alignd/alignd.sock");
}

// align: the output geometry; rectified unless asked, checked like every key.
TEST(DaemonConfig, AlignModeIsRectifiedByDefaultAndCheckedWhenGiven) {
  auto d = parse(kGood);
  ASSERT_TRUE(d) << d.message();
  EXPECT_EQ(d->align.mode, AlignMode::kRectified);
  auto r = parse(std::string(kGood) + "align: {mode: reference, reference_passthrough_px: 0.25}\n");
  ASSERT_TRUE(r) << r.message();
  EXPECT_EQ(r->align.mode, AlignMode::kReference);
  EXPECT_DOUBLE_EQ(r->align.referencePassthroughMaxPx, 0.25);
  for (const char* bad : {"align: {mode: sideways}\n", "align: {mode: reference, typo: 1}\n",
                          "align: {mode: reference, reference_passthrough_px: -1}\n",
                          "align: {reference_passthrough_px: 0.2}\n"}) {
    auto c = parse(std::string(kGood) + bad);
    ASSERT_FALSE(c) << bad;
    EXPECT_NE(c.message().find("align."), std::string::npos) << c.message();
  }
}

// Found by the config fuzzer: a key that is a list used to escape as an
// exception (std::terminate in alignd).
TEST(DaemonConfig, AKeyThatIsAListIsAnErrorNotACrash) {
  auto c = parse(std::string(kGood) + "storage2:\n  ? [a, b]\n  : 1\n? {x: 1}\n: 2\n");
  ASSERT_FALSE(c);
  EXPECT_NE(c.message().find("a key that is a list or mapping"), std::string::npos) << c.message();
}

TEST(DaemonConfig, TheShippedExampleParses) {
  std::ifstream in(std::string(ALIGND_SOURCE_DIR) + "/config/alignd.yaml");
  ASSERT_TRUE(in);
  std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  auto c = parse(text);
  EXPECT_TRUE(c) << c.message();
}

struct BadCase {
  std::string from, to, field, reason;
};

class DaemonConfigBad : public ::testing::TestWithParam<BadCase> {};

TEST_P(DaemonConfigBad, IsRejectedNamingTheFieldAndReason) {
  const BadCase& b = GetParam();
  auto c = parse(with(b.from, b.to));
  ASSERT_FALSE(c) << "accepted: " << with(b.from, b.to);
  EXPECT_NE(c.message().find("test.yaml"), std::string::npos) << c.message();
  EXPECT_NE(c.message().find("'" + b.field + "'"), std::string::npos) << c.message();
  EXPECT_NE(c.message().find(b.reason), std::string::npos) << c.message();
}

INSTANTIATE_TEST_SUITE_P(
    EachField, DaemonConfigBad,
    ::testing::Values(
        BadCase{"calibration: cal.yml\n", "", "calibration", "missing"},
        BadCase{"format: tiff", "format: jpg", "storage.format", "expected one of pgm, tiff, png"},
        BadCase{"altitude_m: 80", "altitude_m: high", "disparity.altitude_m", "expected a number"},
        BadCase{"altitude_m: 80", "altitude_m: -5", "disparity.altitude_m", "must be within"},
        BadCase{"mode: altitude, altitude_m: 80", "mode: altitude", "disparity.altitude_m",
                "missing"},
        BadCase{"mode: altitude", "mode: guess", "disparity.mode",
                "expected one of fixed, altitude"},
        BadCase{"storage: {", "storage: {colour: red, ", "storage.colour", "unknown key"},
        BadCase{"disparity:", "disparty:", "disparty", "unknown key"},
        BadCase{"- source: replay\n    replay: {path: cam1}",
                "- source: webcam\n    replay: {path: cam1}", "cameras[1].source",
                "expected one of replay, aravis, v4l2"},
        BadCase{"  - source: replay\n    replay: {path: cam1}\n", "", "cameras", "at least 2"},
        BadCase{"storage: {root: out, format: tiff}", "storage: [1, 2]", "storage",
                "expected a mapping"},
        BadCase{"storage: {root: out, format: tiff}",
                "storage: {root: out}\npipeline: {queue_depth: 0}", "pipeline.queue_depth",
                "must be within"},
        BadCase{"storage: {root: out, format: tiff}",
                "storage: {root: out}\npipeline: {overflow: sometimes}", "pipeline.overflow",
                "expected one of"},
        BadCase{"storage: {root: out, format: tiff}", "storage: {root: out, png_level: 12}",
                "storage.png_level", "must be within"},
        BadCase{"storage: {root: out, format: tiff}",
                "storage: {root: out}\npipeline: {worker_threads: -1}", "pipeline.worker_threads",
                "must be within"},
        BadCase{"replay: {path: cam0}", "replay: {path: cam0}\n    band: \"<NIR>\"",
                "cameras[0].band", "no '<'"},
        BadCase{"replay: {path: cam1}", "replay: {path: cam1}\n    make: \"Caf\u00e9\"",
                "cameras[1].make", "printable ASCII"},
        BadCase{"replay: {path: cam1}", "replay: {path: cam1}\n    wavelength_nm: 20",
                "cameras[1].wavelength_nm", "must be within"},
        BadCase{"replay: {path: cam1}", "replay: {path: cam1}\n    wavelength_nm: blue",
                "cameras[1].wavelength_nm", "expected a number"},
        BadCase{"replay: {path: cam0}", "replay: {path: cam0}\n    pixel_pitch_um: 0",
                "cameras[0].pixel_pitch_um", "must be within"},
        BadCase{"replay: {path: cam0}", "replay: {path: cam0}\n    colour: red",
                "cameras[0].colour", "unknown key"},
        BadCase{"disparity:", "rig: {name: \"a&b\"}\ndisparity:", "rig.name", "no '&'"},
        BadCase{"disparity:", "rig: {nmae: x}\ndisparity:", "rig.nmae", "unknown key"}));

// The cameras' metadata fields: what the TIFF frames say about each camera.
TEST(DaemonConfig, CameraMetadataFieldsReachTheFrameTags) {
  auto c = parse(with("replay: {path: cam1}",
                      "replay: {path: cam1}\n    make: Example Optics\n    model: NIR-1280\n"
                      "    band: NIR940\n    wavelength_nm: 940\n    pixel_pitch_um: 4.8") +
                 "rig: {name: test-rig}\n");
  ASSERT_TRUE(c) << c.message();
  const FrameTags& t0 = c->storage.frameTags[0];
  const FrameTags& t1 = c->storage.frameTags[1];
  EXPECT_EQ(t0.make, "");
  EXPECT_EQ(t0.band, "");
  EXPECT_EQ(t0.wavelengthNm, 0.0);
  EXPECT_EQ(t0.rigCameraIndex, 0);
  EXPECT_EQ(c->cameras[0].pixelPitchUm, 0.0);
  EXPECT_EQ(t1.make, "Example Optics");
  EXPECT_EQ(t1.model, "NIR-1280");
  EXPECT_EQ(t1.band, "NIR940");
  EXPECT_EQ(t1.wavelengthNm, 940.0);
  EXPECT_EQ(t1.rigName, "test-rig");
  EXPECT_EQ(t1.rigCameraIndex, 1);
  EXPECT_EQ(c->cameras[1].pixelPitchUm, 4.8);
}

TEST(DaemonConfig, NotYamlAndMissingFileAreClearErrors) {
  auto c = parse("cameras: [unclosed");
  ASSERT_FALSE(c);
  EXPECT_NE(c.message().find("not valid YAML"), std::string::npos) << c.message();
  auto m = loadDaemonConfig("/nonexistent/alignd.yaml");
  ASSERT_FALSE(m);
  EXPECT_NE(m.message().find("/nonexistent/alignd.yaml"), std::string::npos);
}

}  // namespace
}  // namespace alignd
