// config/calibration-example.yml is the simulator's reference rig, loadable
// as it stands.

#include <gtest/gtest.h>
#include <opencv2/core.hpp>

#include "daemon/align/calibration.h"
#include "daemon/align/rig_aligner.h"
#include "tests/support/paths.h"
#include "tools/simulate/reference_rig.h"

namespace alignd {
namespace {

TEST(ExampleCalibration, IsTheReferenceRig) {
  const std::string path = std::string(ALIGND_SOURCE_DIR) + "/config/calibration-example.yml";
  Result<RigCalibration> loaded = loadCalibration(path);
  ASSERT_TRUE(loaded) << loaded.message();
  const RigCalibration rig = sim::referenceRig();
  ASSERT_EQ(loaded->cameraCount(), rig.cameraCount());
  EXPECT_EQ(loaded->imageSize, cv::Size(1280, 1024));
  for (int i = 0; i < rig.cameraCount(); ++i) {
    SCOPED_TRACE(i);
    EXPECT_LE(cv::norm(loaded->cameras[i].K, rig.cameras[i].K, cv::NORM_INF), 1e-9);
    ASSERT_EQ(loaded->cameras[i].D.size(), rig.cameras[i].D.size());
    EXPECT_LE(cv::norm(loaded->cameras[i].D, rig.cameras[i].D, cv::NORM_INF), 1e-12);
    EXPECT_LE(cv::norm(loaded->R[i], rig.R[i], cv::NORM_INF), 1e-12);
    EXPECT_LE(cv::norm(loaded->T[i], rig.T[i], cv::NORM_INF), 1e-12);
  }
  Result<RigAligner> a = RigAligner::create(loaded.value());
  ASSERT_TRUE(a) << a.message();
  // The numbers the file's comments quote.
  EXPECT_NEAR(a->baseline(), 0.15, 0.001);
  EXPECT_NEAR(a->rectifiedFocalPx(), 10110.0, 1.0);
  EXPECT_NEAR(a->disparityForAltitude(60.0), 25.3, 0.05);
  EXPECT_NEAR(a->disparityForAltitude(100.0), 15.2, 0.05);
  EXPECT_NEAR(a->disparityForAltitude(120.0), 12.6, 0.05);
}

}  // namespace
}  // namespace alignd
