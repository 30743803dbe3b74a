// Raw frame storage (storage.raw) and what `alignd replay --session` checks
// before it re-aligns: real SessionWriter sessions in a temporary directory,
// the real provenance writer, the shipped example calibration.

#include "daemon/app/session_replay.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <memory>
#include <sstream>
#include <string>
#include <vector>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "daemon/align/calibration.h"
#include "daemon/app/daemon_config.h"
#include "daemon/app/provenance.h"
#include "daemon/core/frame_pool.h"
#include "daemon/storage/session_writer.h"
#include "tests/support/paths.h"

namespace alignd {
namespace {

namespace fs = std::filesystem;

const std::string kCalibration = std::string(ALIGND_SOURCE_DIR) + "/config/calibration-example.yml";
// Not exactly representable with 6 decimals: what disparity_exact is for.
const double kDisparities[] = {1.0 / 3.0, 17.123456789012345, 0.1 + 0.2};

class RawFramesTest : public ::testing::Test {
 protected:
  void SetUp() override {
    std::string tmpl = (fs::temp_directory_path() / "alignd_rawframes_XXXXXX").string();
    ASSERT_NE(mkdtemp(tmpl.data()), nullptr);
    dir_ = tmpl;
  }
  void TearDown() override {
    std::error_code ec;
    fs::remove_all(dir_, ec);
  }

  // A session of three sets (two cameras, 64x48 8-bit), each with a different
  // disparity; raw frames stored when `raw`.
  fs::path record(bool raw, ImageFormat rawFormat = ImageFormat::kPgm) {
    StorageOptions o;
    o.root = dir_ / "out";
    o.minFreeBytes = 0;
    o.cameras = 2;
    o.rawEnabled = raw;
    o.rawFormat = rawFormat;
    auto w = SessionWriter::open(o);
    EXPECT_TRUE(w) << w.message();
    if (!w) return {};
    FramePool aligned(4, cv::Size(64, 48), CV_8UC1);
    FramePool captured(4, cv::Size(64, 48), CV_8UC1);
    cv::RNG rng(7);
    for (std::uint64_t k = 0; k < 3; ++k) {
      FrameSet set, rawSet;
      set.seq = rawSet.seq = 10 + k;  // not from 0: the numbering is the recorded one
      set.cameras = rawSet.cameras = 2;
      set.disparityPx = kDisparities[k];
      set.disparitySource = k == 0 ? DisparitySource::kFixed : DisparitySource::kTracked;
      for (int c = 0; c < 2; ++c) {
        Frame* a = aligned.tryAcquire();
        Frame* r = captured.tryAcquire();
        rng.fill(a->image, cv::RNG::UNIFORM, 0, 256);
        rng.fill(r->image, cv::RNG::UNIFORM, 0, 256);
        a->info.timestampNs = r->info.timestampNs = 1'000'000'000 * static_cast<std::int64_t>(k);
        set.frames[static_cast<std::size_t>(c)] = a;
        rawSet.frames[static_cast<std::size_t>(c)] = r;
        rawImages_.push_back(r->image.clone());
      }
      Status s = w.value()->write(set, std::nullopt, false, raw ? &rawSet : nullptr);
      EXPECT_TRUE(s) << s.message();
      for (int c = 0; c < 2; ++c) {
        aligned.release(set.frames[static_cast<std::size_t>(c)]);
        captured.release(rawSet.frames[static_cast<std::size_t>(c)]);
      }
    }
    const fs::path session = w.value()->sessionDir();
    EXPECT_TRUE(w.value()->close());
    return session;
  }

  // provenance.json with the calibration copy and the alignment record, as a run writes it.
  static void writeRecord(const fs::path& session) {
    RunRequest request;
    request.storage.rawEnabled = true;
    auto calibration = loadCalibration(kCalibration);
    ASSERT_TRUE(calibration) << calibration.message();
    auto aligner = RigAligner::create(calibration.value());
    ASSERT_TRUE(aligner) << aligner.message();
    ProvenanceInput in{
        {"alignd", "replay"}, "", kCalibration, "", alignmentRecord(request, aligner.value())};
    Status s = writeProvenance(session, in);
    ASSERT_TRUE(s) << s.message();
  }

  SessionReplayArgs args(const fs::path& session) const {
    SessionReplayArgs a;
    a.session = session;
    a.out = dir_ / "realigned";
    return a;
  }

  fs::path dir_;
  std::vector<cv::Mat> rawImages_;
};

TEST_F(RawFramesTest, RawFramesAreStoredBesideTheAlignedOnesAndNamedByTheIndex) {
  const fs::path session = record(true);
  ASSERT_FALSE(session.empty());
  std::ifstream in(session / "index.csv");
  std::string header;
  std::getline(in, header);
  EXPECT_EQ(header,
            "seq,t_cam0_ns,t_cam1_ns,disparity_px,disparity_source,align_ms,ssim,file_cam0,"
            "file_cam1,disparity_exact,disparity_base_exact,disparity_offset_exact,raw_cam0,"
            "raw_cam1");
  auto rows = readIndex(session / "index.csv");
  ASSERT_TRUE(rows) << rows.message();
  ASSERT_EQ(rows->size(), 3u);
  for (std::size_t k = 0; k < 3; ++k) {
    const IndexRow& row = rows.value()[k];
    EXPECT_EQ(row.seq, 10 + k);
    ASSERT_TRUE(row.disparityExact.has_value());
    // Bit for bit, where the 6-decimal column is not.
    EXPECT_EQ(std::memcmp(&*row.disparityExact, &kDisparities[k], sizeof(double)), 0)
        << *row.disparityExact;
    EXPECT_NE(row.disparityPx, kDisparities[k]);
    // The maps' disparity and the offset on top, each bit for bit (no offset here).
    ASSERT_TRUE(row.disparityBaseExact.has_value() && row.disparityOffsetExact.has_value());
    EXPECT_EQ(std::memcmp(&*row.disparityBaseExact, &kDisparities[k], sizeof(double)), 0);
    EXPECT_EQ(*row.disparityOffsetExact, 0.0);
    ASSERT_EQ(row.rawFiles.size(), 2u);
    for (int c = 0; c < 2; ++c) {
      char name[64];
      std::snprintf(name, sizeof name, "raw/cam%d/%06zu.pgm", c, 10 + k);
      EXPECT_EQ(row.rawFiles[static_cast<std::size_t>(c)], name);
      const cv::Mat back = cv::imread((session / name).string(), cv::IMREAD_UNCHANGED);
      ASSERT_FALSE(back.empty()) << name;
      EXPECT_EQ(cv::norm(back, rawImages_[k * 2 + static_cast<std::size_t>(c)], cv::NORM_INF), 0)
          << name;
      // The aligned file of the same number is there too.
      EXPECT_TRUE(fs::exists(session / row.files[static_cast<std::size_t>(c)]));
    }
  }
}

TEST_F(RawFramesTest, RawFormatMayDifferFromTheAlignedOne) {
  const fs::path session = record(true, ImageFormat::kPng);
  auto rows = readIndex(session / "index.csv");
  ASSERT_TRUE(rows) << rows.message();
  EXPECT_EQ(rows->front().rawFiles[1], "raw/cam1/000010.png");
  EXPECT_EQ(rows->front().files[1], "cam1/000010.pgm");
  const cv::Mat back = cv::imread((session / "raw/cam1/000010.png").string(), cv::IMREAD_UNCHANGED);
  ASSERT_FALSE(back.empty());
  EXPECT_EQ(cv::norm(back, rawImages_[1], cv::NORM_INF), 0);
}

TEST_F(RawFramesTest, WithoutRawTheIndexIsAsBeforeAndReadsWithoutTheColumns) {
  const fs::path session = record(false);
  EXPECT_FALSE(fs::exists(session / "raw"));
  std::ifstream in(session / "index.csv");
  std::string header;
  std::getline(in, header);
  EXPECT_EQ(header,
            "seq,t_cam0_ns,t_cam1_ns,disparity_px,disparity_source,align_ms,ssim,file_cam0,"
            "file_cam1");
  auto rows = readIndex(session / "index.csv");
  ASSERT_TRUE(rows) << rows.message();
  ASSERT_EQ(rows->size(), 3u);
  EXPECT_TRUE(rows->front().rawFiles.empty());
  EXPECT_FALSE(rows->front().disparityExact.has_value());
}

TEST_F(RawFramesTest, IndexWithRawColumnsForSomeCamerasOnlyIsAnError) {
  fs::create_directories(dir_);
  const fs::path p = dir_ / "index.csv";
  std::ofstream(p) << "seq,t_cam0_ns,t_cam1_ns,disparity_px,disparity_source,align_ms,file_cam0,"
                      "file_cam1,disparity_exact,raw_cam0\n"
                   << "0,1,1,1.000000,fixed,0.1,cam0/0.pgm,cam1/0.pgm,1,raw/cam0/0.pgm\n";
  auto rows = readIndex(p);
  ASSERT_FALSE(rows);
  EXPECT_NE(rows.message().find("raw_cam1"), std::string::npos) << rows.message();
}

TEST_F(RawFramesTest, RawEnabledWithoutRawFramesWritesNothing) {
  StorageOptions o;
  o.root = dir_ / "out";
  o.minFreeBytes = 0;
  o.rawEnabled = true;
  auto w = SessionWriter::open(o);
  ASSERT_TRUE(w) << w.message();
  FramePool pool(2, cv::Size(16, 8), CV_8UC1);
  FrameSet set;
  set.cameras = 2;
  set.frames[0] = pool.tryAcquire();
  set.frames[1] = pool.tryAcquire();
  Status s = w.value()->write(set);
  EXPECT_FALSE(s);
  EXPECT_NE(s.message().find("raw frames"), std::string::npos) << s.message();
  EXPECT_TRUE(fs::is_empty(w.value()->sessionDir() / "cam0"));
  EXPECT_TRUE(fs::is_empty(w.value()->sessionDir() / "raw" / "cam0"));
  EXPECT_EQ(w.value()->counters().setsNotStored, 1u);
}

TEST_F(RawFramesTest, ConfigKeyStorageRawIsCheckedLikeEveryOther) {
  const std::string base =
      "calibration: cal.yml\ncameras:\n  - source: replay\n    replay: {path: a}\n"
      "  - source: replay\n    replay: {path: b}\n";
  auto def = parseDaemonConfig(base + "storage: {format: tiff}\n", "t.yaml", "/x");
  ASSERT_TRUE(def) << def.message();
  EXPECT_FALSE(def->storage.rawEnabled);
  EXPECT_EQ(def->storage.rawFormat, ImageFormat::kTiff);  // defaults to storage.format
  auto on =
      parseDaemonConfig(base + "storage: {raw: {enabled: true, format: png}}\n", "t.yaml", "/x");
  ASSERT_TRUE(on) << on.message();
  EXPECT_TRUE(on->storage.rawEnabled);
  EXPECT_EQ(on->storage.rawFormat, ImageFormat::kPng);
  for (const auto& [yaml, field] :
       {std::pair<std::string, std::string>{"storage: {raw: {enabled: maybe}}\n",
                                            "storage.raw.enabled"},
        {"storage: {raw: {format: jpeg}}\n", "storage.raw.format"},
        {"storage: {raw: {enabeld: true}}\n", "storage.raw.enabeld"},
        {"storage: {raw: true}\n", "storage.raw"}}) {
    auto bad = parseDaemonConfig(base + yaml, "t.yaml", "/x");
    ASSERT_FALSE(bad) << yaml;
    EXPECT_NE(bad.message().find(field), std::string::npos) << bad.message();
  }
}

TEST_F(RawFramesTest, ReplayRequestFollowsTheRecordedSets) {
  const fs::path session = record(true);
  writeRecord(session);
  auto r = sessionReplayRequest(args(session));
  ASSERT_TRUE(r) << r.message();
  const RunRequest& req = r.value();
  EXPECT_EQ(req.sources.size(), 2u);
  ASSERT_EQ(req.pipeline.realignment.recordedSets.size(), 3u);
  for (std::size_t k = 0; k < 3; ++k) {
    EXPECT_EQ(req.pipeline.realignment.recordedSets[k].seq, 10 + k);
    EXPECT_EQ(std::memcmp(&req.pipeline.realignment.recordedSets[k].disparityPx, &kDisparities[k],
                          sizeof(double)),
              0);
    EXPECT_EQ(req.pipeline.realignment.recordedSets[k].source,
              k == 0 ? DisparitySource::kFixed : DisparitySource::kTracked);
  }
  EXPECT_FALSE(req.pipeline.alignment.trackDisparity);
  EXPECT_EQ(req.calibration, (session / "calibration" / "calibration-example.yml").string());
  EXPECT_EQ(req.storage.root, dir_ / "realigned");
}

// The maps' disparity and the offset on top are taken as recorded; an index
// from before offsets (disparity_exact only) has the whole disparity in its
// maps; one of the two columns without the other is an error.
TEST_F(RawFramesTest, ReplayRequestTakesTheRecordedMapsDisparityAndOffset) {
  const fs::path session = record(true);
  writeRecord(session);
  const fs::path index = session / "index.csv";
  std::ifstream in(index);
  std::string header, line;
  std::getline(in, header);
  std::vector<std::vector<std::string>> rows;
  while (std::getline(in, line)) {
    std::vector<std::string> f;
    std::stringstream ss(line);
    for (std::string v; std::getline(ss, v, ',');) f.push_back(v);
    rows.push_back(f);
  }
  in.close();
  std::vector<std::string> names;
  std::stringstream hs(header);
  for (std::string v; std::getline(hs, v, ',');) names.push_back(v);
  const auto col = [&](const std::string& n) {
    return static_cast<std::size_t>(std::find(names.begin(), names.end(), n) - names.begin());
  };
  const auto write = [&](bool base, bool offset) {
    std::ofstream out(index, std::ios::trunc);
    for (std::size_t i = 0; i < names.size(); ++i) {
      if ((!base && i == col("disparity_base_exact")) ||
          (!offset && i == col("disparity_offset_exact"))) {
        continue;
      }
      out << (i == 0 ? "" : ",") << names[i];
    }
    out << "\n";
    for (std::size_t k = 0; k < rows.size(); ++k) {
      for (std::size_t i = 0; i < names.size(); ++i) {
        if ((!base && i == col("disparity_base_exact")) ||
            (!offset && i == col("disparity_offset_exact"))) {
          continue;
        }
        std::string v = rows[k][i];
        if (i == col("disparity_base_exact")) v = "30.25";
        if (i == col("disparity_offset_exact")) v = k == 1 ? "-0.75" : "0.5";
        out << (i == 0 ? "" : ",") << v;
      }
      out << "\n";
    }
  };
  write(true, true);
  auto r = sessionReplayRequest(args(session));
  ASSERT_TRUE(r) << r.message();
  ASSERT_EQ(r->pipeline.realignment.recordedSets.size(), 3u);
  for (std::size_t k = 0; k < 3; ++k) {
    EXPECT_EQ(r->pipeline.realignment.recordedSets[k].disparityPx, 30.25);
    EXPECT_EQ(r->pipeline.realignment.recordedSets[k].offsetPx, k == 1 ? -0.75 : 0.5);
  }
  write(false, false);
  r = sessionReplayRequest(args(session));
  ASSERT_TRUE(r) << r.message();
  for (std::size_t k = 0; k < 3; ++k) {
    EXPECT_EQ(std::memcmp(&r->pipeline.realignment.recordedSets[k].disparityPx, &kDisparities[k],
                          sizeof(double)),
              0);
    EXPECT_EQ(r->pipeline.realignment.recordedSets[k].offsetPx, 0.0);
  }
  write(true, false);
  r = sessionReplayRequest(args(session));
  ASSERT_FALSE(r);
  EXPECT_NE(r.message().find("disparity_offset_exact"), std::string::npos) << r.message();
}

TEST_F(RawFramesTest, SessionWithoutRawFramesIsAnErrorNamingItAndTheReason) {
  const fs::path session = record(false);
  writeRecord(session);
  auto r = sessionReplayRequest(args(session));
  ASSERT_FALSE(r);
  EXPECT_NE(r.message().find(session.string()), std::string::npos) << r.message();
  EXPECT_NE(r.message().find("without raw frames"), std::string::npos) << r.message();
}

TEST_F(RawFramesTest, MissingRawFileIsAnErrorNamingTheFile) {
  const fs::path session = record(true);
  writeRecord(session);
  fs::remove(session / "raw/cam1/000011.pgm");
  auto r = sessionReplayRequest(args(session));
  ASSERT_FALSE(r);
  EXPECT_NE(r.message().find((session / "raw/cam1/000011.pgm").string()), std::string::npos)
      << r.message();
  EXPECT_NE(r.message().find("missing"), std::string::npos) << r.message();
}

TEST_F(RawFramesTest, MissingSessionOrAlignmentRecordIsAnError) {
  auto none = sessionReplayRequest(args(dir_ / "nope"));
  ASSERT_FALSE(none);
  EXPECT_NE(none.message().find("does not exist"), std::string::npos) << none.message();

  const fs::path session = record(true);
  auto noProvenance = sessionReplayRequest(args(session));
  ASSERT_FALSE(noProvenance);
  EXPECT_NE(noProvenance.message().find("provenance.json"), std::string::npos)
      << noProvenance.message();

  // A provenance.json without the alignment record (an older recording).
  ProvenanceInput in{{"alignd"}, "", kCalibration, "", nullptr};
  ASSERT_TRUE(writeProvenance(session, in));
  auto noRecord = sessionReplayRequest(args(session));
  ASSERT_FALSE(noRecord);
  EXPECT_NE(noRecord.message().find("\"alignment\""), std::string::npos) << noRecord.message();
}

}  // namespace
}  // namespace alignd
