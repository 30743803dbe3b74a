// alignd-eval's library on real files: a small ray-cast flight (the truth
// directory alignd-simulate writes) and sessions written by the real
// SessionWriter from frames aligned with the real fused maps.

#include "tools/eval/session_eval.h"

#include <cstdlib>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include "daemon/align/calibration.h"
#include "daemon/align/rig_aligner.h"
#include "daemon/core/frame_set.h"
#include "daemon/storage/session_writer.h"
#include "tools/simulate/ground_scene.h"
#include "tools/simulate/ground_truth.h"
#include "tools/simulate/ray_caster.h"
#include "tools/simulate/reference_rig.h"

namespace alignd {
namespace {

namespace fs = std::filesystem;

constexpr int kFrames = 3;
constexpr std::int64_t kT0 = 1'767'225'600'000'000'000;
constexpr std::int64_t kPeriod = 200'000'000;

class SessionEval : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    std::string tmpl = (fs::temp_directory_path() / "alignd-eval-XXXXXX").string();
    ASSERT_NE(::mkdtemp(tmpl.data()), nullptr);
    root_ = new fs::path(tmpl);
    truth_ = new fs::path(*root_ / "flight");
    for (const char* sub : {"cam0", "cam1"}) fs::create_directories(*truth_ / sub);

    const RigCalibration rig = sim::referenceRig(cv::Size(640, 512));
    ASSERT_TRUE(saveCalibration(rig, (*truth_ / "calibration.yml").string()));
    Result<RigAligner> a = RigAligner::create(rig);
    ASSERT_TRUE(a) << a.message();
    const sim::RayCaster caster(rig, 1);
    const sim::GroundScene scene(11);
    sim::RenderSettings settings;
    settings.response = {sim::CameraResponse{}, sim::CameraResponse{1.03, 2.0}};
    std::vector<sim::GroundTruthRow> rows;
    raw_ = new std::vector<std::vector<cv::Mat>>(2);
    for (int f = 0; f < kFrames; ++f) {
      const double altitude = 70.0 + 10.0 * f;
      const sim::RigPose pose = sim::RigPose::nadir(0.0, 2.0 * f, altitude);
      char name[32];
      std::snprintf(name, sizeof name, "%06d.png", f);
      for (int c = 0; c < 2; ++c) {
        cv::Mat image = caster.renderGround(c, pose, scene, settings, static_cast<unsigned>(f));
        ASSERT_TRUE(cv::imwrite((*truth_ / ("cam" + std::to_string(c)) / name).string(), image));
        (*raw_)[static_cast<std::size_t>(c)].push_back(image);
      }
      sim::GroundTruthRow row;
      row.frame = f;
      row.timestampNs = kT0 + f * kPeriod;
      row.altitudeM = altitude;
      row.plane = sim::groundPlaneInCam0(pose);
      row.trueDisparityPx = sim::trueDisparity(a.value(), row.plane);
      rows.push_back(row);
    }
    ASSERT_TRUE(sim::writeGroundTruth((*truth_ / "ground_truth.csv").string(), rows));
    truthRows_ = new std::vector<sim::GroundTruthRow>(rows);
  }
  static void TearDownTestSuite() {
    std::error_code ec;
    fs::remove_all(*root_, ec);
    delete root_;
    delete truth_;
    delete raw_;
    delete truthRows_;
  }

  // Aligns the flight with `disparity(frame)` and writes it as alignd would
  // (camera 1 with the maps of `camera1OffsetPx` more disparity than the
  // index says, when not 0). Returns the session directory.
  template <typename Disparity>
  static fs::path writeSession(const std::string& name, Disparity disparity,
                               std::int64_t timeOffsetNs = 0, double camera1OffsetPx = 0.0) {
    Result<RigCalibration> cal = loadCalibration((*truth_ / "calibration.yml").string());
    EXPECT_TRUE(cal);
    Result<RigAligner> a = RigAligner::create(cal.value());
    EXPECT_TRUE(a);
    StorageOptions options;
    options.root = *root_ / name;
    options.cameras = 2;
    options.format = ImageFormat::kPng;
    options.minFreeBytes = 0;
    options.fsync = FsyncPolicy::kNone;
    Result<std::unique_ptr<SessionWriter>> writer = SessionWriter::open(options);
    EXPECT_TRUE(writer) << writer.message();
    for (int f = 0; f < kFrames; ++f) {
      const double d = disparity(f);
      std::unique_ptr<MapSet> maps = a->buildMaps(d);
      EXPECT_TRUE(maps);
      std::unique_ptr<MapSet> maps1 = a->buildMaps(d + camera1OffsetPx);
      EXPECT_TRUE(maps1);
      Frame frames[2];
      FrameSet set;
      set.seq = static_cast<std::uint64_t>(f);
      set.cameras = 2;
      set.disparityPx = d;
      set.alignNs = 2'000'000;
      for (int c = 0; c < 2; ++c) {
        const cv::Mat& raw = (*raw_)[static_cast<std::size_t>(c)][static_cast<std::size_t>(f)];
        frames[c].image.create(a->outputSize(), raw.type());
        const MapSet& used = c == 1 ? *maps1 : *maps;
        EXPECT_TRUE(used.maps[static_cast<std::size_t>(c)].apply(raw, frames[c].image));
        frames[c].info.camera = c;
        frames[c].info.timestampNs = kT0 + f * kPeriod + timeOffsetNs;
        set.frames[static_cast<std::size_t>(c)] = &frames[c];
      }
      Status st = writer.value()->write(set);
      EXPECT_TRUE(st) << st.message();
    }
    const fs::path dir = writer.value()->sessionDir();
    EXPECT_TRUE(writer.value()->close());
    return dir;
  }

  static eval::EvalOptions optionsFor(const fs::path& session) {
    eval::EvalOptions o;
    o.session = session;
    o.truth = *truth_;
    return o;
  }

  static fs::path* root_;
  static fs::path* truth_;
  static std::vector<std::vector<cv::Mat>>* raw_;
  static std::vector<sim::GroundTruthRow>* truthRows_;
};

fs::path* SessionEval::root_ = nullptr;
fs::path* SessionEval::truth_ = nullptr;
std::vector<std::vector<cv::Mat>>* SessionEval::raw_ = nullptr;
std::vector<sim::GroundTruthRow>* SessionEval::truthRows_ = nullptr;

TEST_F(SessionEval, TrueDisparityMeasuresAsAligned) {
  const fs::path session = writeSession(
      "true", [](int f) { return (*truthRows_)[static_cast<std::size_t>(f)].trueDisparityPx; });
  // The output root holding one session is accepted as well as the session.
  Result<eval::SessionEvaluation> e = eval::evaluateSession(optionsFor(session.parent_path()));
  ASSERT_TRUE(e) << e.message();
  EXPECT_EQ(e->sessionDir, session);
  ASSERT_EQ(e->frames.size(), static_cast<std::size_t>(kFrames));
  for (int f = 0; f < kFrames; ++f) {
    const eval::FrameEvaluation& fe = e->frames[static_cast<std::size_t>(f)];
    EXPECT_EQ(fe.truthFrame, f);
    EXPECT_NEAR(fe.trueDisparityPx, (*truthRows_)[static_cast<std::size_t>(f)].trueDisparityPx,
                1e-6);  // ground_truth.csv keeps 6 decimals
    ASSERT_EQ(fe.epe.size(), 1u);
    EXPECT_LT(fe.epe[0].mean, 0.3);
    EXPECT_GT(fe.ssimAfter[0], fe.ssimBefore[0] + 0.2);
  }
  EXPECT_LT(e->epe.mean, 0.3);
  EXPECT_LT(e->epe.p95, 0.3);
  EXPECT_GT(e->ssimAfterMin, 0.85);
  EXPECT_NEAR(e->meanAlignMs, 2.0, 1e-9);

  const std::string summary = eval::formatSummary(e.value());
  EXPECT_NE(summary.find("3 sets aligned"), std::string::npos) << summary;
  EXPECT_NE(summary.find("alignment error vs ground truth"), std::string::npos) << summary;
  const nlohmann::json j = nlohmann::json::parse(eval::formatJson(e.value()));
  EXPECT_EQ(j["sets"], kFrames);
  EXPECT_EQ(j["frames"].size(), static_cast<std::size_t>(kFrames));
  EXPECT_DOUBLE_EQ(j["epe"]["mean_px"].get<double>(), e->epe.mean);
}

// The measurement can fail: a session aligned 1.5 px off measures 1.5 px off,
// and its SSIM drops.
TEST_F(SessionEval, WrongDisparityMeasuresTheError) {
  const fs::path good = writeSession(
      "good", [](int f) { return (*truthRows_)[static_cast<std::size_t>(f)].trueDisparityPx; });
  const fs::path bad = writeSession("bad", [](int f) {
    return (*truthRows_)[static_cast<std::size_t>(f)].trueDisparityPx + 1.5;
  });
  Result<eval::SessionEvaluation> g = eval::evaluateSession(optionsFor(good));
  Result<eval::SessionEvaluation> b = eval::evaluateSession(optionsFor(bad));
  ASSERT_TRUE(g && b) << g.message() << b.message();
  EXPECT_NEAR(b->epe.mean, 1.5, 0.1);
  EXPECT_LT(b->ssimAfterMean, g->ssimAfterMean - 0.1);
}

TEST_F(SessionEval, BadInputNamesTheCause) {
  const fs::path session = writeSession(
      "input", [](int f) { return (*truthRows_)[static_cast<std::size_t>(f)].trueDisparityPx; });

  Result<eval::SessionEvaluation> none = eval::evaluateSession(optionsFor(*root_ / "nowhere"));
  ASSERT_FALSE(none);
  EXPECT_NE(none.message().find("nowhere': does not exist"), std::string::npos) << none.message();

  eval::EvalOptions noTruth = optionsFor(session);
  noTruth.truth = *root_ / "no-flight";
  Result<eval::SessionEvaluation> t = eval::evaluateSession(noTruth);
  ASSERT_FALSE(t);
  EXPECT_NE(t.message().find("no-flight"), std::string::npos) << t.message();

  // Timestamps that are not the flight's.
  const fs::path shifted = writeSession(
      "shifted", [](int f) { return (*truthRows_)[static_cast<std::size_t>(f)].trueDisparityPx; },
      kPeriod / 2);
  Result<eval::SessionEvaluation> s = eval::evaluateSession(optionsFor(shifted));
  ASSERT_FALSE(s);
  EXPECT_NE(s.message().find("seq 0: t_cam0_ns"), std::string::npos) << s.message();
  EXPECT_NE(s.message().find("matches no frame"), std::string::npos) << s.message();

  // An aligned file the index names is gone.
  Result<std::vector<IndexRow>> index = readIndex(session / "index.csv");
  ASSERT_TRUE(index && index->size() == static_cast<std::size_t>(kFrames));
  const fs::path victim = session / index->at(1).files[1];
  ASSERT_TRUE(fs::remove(victim));
  Result<eval::SessionEvaluation> m = eval::evaluateSession(optionsFor(session));
  ASSERT_FALSE(m);
  EXPECT_NE(m.message().find(victim.string() + "': missing"), std::string::npos) << m.message();

  // An aligned frame of the wrong size.
  cv::imwrite(victim.string(), cv::Mat(100, 100, CV_8U, cv::Scalar(7)));
  Result<eval::SessionEvaluation> z = eval::evaluateSession(optionsFor(session));
  ASSERT_FALSE(z);
  EXPECT_NE(z.message().find("100x100, the calibration says 640x512"), std::string::npos)
      << z.message();

  // A reference frame that is not the flight's raw frame through these maps
  // (another flight, calibration or alpha): caught before any number is made.
  const fs::path other = writeSession(
      "other", [](int f) { return (*truthRows_)[static_cast<std::size_t>(f)].trueDisparityPx; });
  Result<std::vector<IndexRow>> otherIndex = readIndex(other / "index.csv");
  ASSERT_TRUE(otherIndex);
  const fs::path ref0 = other / otherIndex->at(0).files[0];
  fs::copy_file(other / otherIndex->at(2).files[0], ref0, fs::copy_options::overwrite_existing);
  Result<eval::SessionEvaluation> o = eval::evaluateSession(optionsFor(other));
  ASSERT_FALSE(o);
  EXPECT_NE(o.message().find("'" + ref0.string() + "' is not raw frame"), std::string::npos)
      << o.message();
}

// Camera 1's file is checked against its own raw frame through its own maps,
// not only camera 0's: written with the maps of another disparity (0.5 px, a
// quarter of what the end-to-end tests allow) while the index names the
// true one, the session is refused, naming that file.
TEST_F(SessionEval, ACameraFileWrittenWithOtherMapsIsCaught) {
  const fs::path session = writeSession(
      "camera1-off",
      [](int f) { return (*truthRows_)[static_cast<std::size_t>(f)].trueDisparityPx; }, 0, 0.5);
  Result<std::vector<IndexRow>> index = readIndex(session / "index.csv");
  ASSERT_TRUE(index && !index->empty());
  Result<eval::SessionEvaluation> e = eval::evaluateSession(optionsFor(session));
  ASSERT_FALSE(e) << "camera 1 written 0.5 px off measured as aligned";
  const fs::path cam1 = session / index->at(0).files[1];
  EXPECT_NE(e.message().find("'" + cam1.string() + "' is not raw frame"), std::string::npos)
      << e.message();
  EXPECT_NE(e.message().find("through camera 1's maps"), std::string::npos) << e.message();

  // Written with its own maps, each camera's file differs from its raw frame
  // through them by remap rounding only.
  const fs::path good = writeSession("camera1-good", [](int f) {
    return (*truthRows_)[static_cast<std::size_t>(f)].trueDisparityPx;
  });
  Result<eval::SessionEvaluation> g = eval::evaluateSession(optionsFor(good));
  ASSERT_TRUE(g) << g.message();
  for (const eval::FrameEvaluation& f : g->frames) {
    ASSERT_EQ(f.imageDifferenceDn.size(), 1u);
    EXPECT_LT(f.imageDifferenceDn[0], 0.5) << "seq " << f.seq;
    EXPECT_LT(f.referenceDifferenceDn, 0.5) << "seq " << f.seq;
  }
}

}  // namespace
}  // namespace alignd
