// Reference-geometry maps against the rig's own model: a ground point's
// output pixel must read camera i's raw image where camera i sees that point.
#include "daemon/align/reference_geometry.h"

#include <cmath>
#include <cstdio>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include "daemon/align/rig_aligner.h"
#include "tests/unit/align/test_rig.h"

namespace alignd {
namespace {

using test::makeRig;

// The raw source position a fixed-point map samples at output pixel (x, y).
cv::Point2d sampled(const FusedRectifyMap& map, int x, int y) {
  if (map.isPassthrough()) return {double(x), double(y)};
  const cv::Vec2s i = map.xy().at<cv::Vec2s>(y, x);
  const int f = map.fraction().at<std::uint16_t>(y, x);
  return {i[0] + (f & 31) / 32.0, i[1] + (f >> 5) / 32.0};
}

// The ray (z = 1) of output pixel u: the raw reference pixel's when the
// reference is passed through (checked by reprojecting it), else K_0⁻¹·u.
cv::Vec3d outputRay(const RigCalibration& rig, bool passthrough, cv::Point2d u) {
  const CameraIntrinsics& c0 = rig.cameras[0];
  if (!passthrough) {
    const cv::Vec3d r = c0.K.inv() * cv::Vec3d(u.x, u.y, 1.0);
    return r / r[2];
  }
  std::vector<cv::Point2d> in{u}, ray;
  cv::undistortPoints(
      in, ray, cv::Mat(c0.K), c0.D, cv::noArray(), cv::noArray(),
      cv::TermCriteria(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, 200, 1e-10));
  std::vector<cv::Point2d> back;
  cv::projectPoints(std::vector<cv::Point3d>{{ray[0].x, ray[0].y, 1.0}}, cv::Vec3d(), cv::Vec3d(),
                    cv::Mat(c0.K), c0.D, back);
  EXPECT_LT(cv::norm(back[0] - u), 1e-6) << "undistortion did not converge";
  return {ray[0].x, ray[0].y, 1.0};
}

// Camera i's raw pixel of a point in camera 0's frame (OpenCV's own projection).
cv::Point2d seenBy(const RigCalibration& rig, int i, const cv::Vec3d& x) {
  cv::Vec3d rvec;
  cv::Rodrigues(rig.R[static_cast<std::size_t>(i)], rvec);
  std::vector<cv::Point2d> p;
  cv::projectPoints(std::vector<cv::Point3d>{{x[0], x[1], x[2]}}, rvec,
                    rig.T[static_cast<std::size_t>(i)], cv::Mat(rig.cameras[i].K), rig.cameras[i].D,
                    p);
  return p[0];
}

struct Worst {
  double reference = 0.0, other = 0.0;
  int samples = 0;
};

// For every 7th output pixel of the valid overlap: the ground point X it shows
// (its ray meets the plane n·X = f·B/d), and how far each camera's map reads
// from where that camera really sees X.
Worst groundError(const RigAligner& aligner, double d) {
  const ReferenceGeometry* g = aligner.referenceGeometry();
  auto maps = aligner.buildMaps(d);
  Worst w;
  if (g == nullptr || !maps) {
    ADD_FAILURE() << "no reference geometry / maps";
    return w;
  }
  const RigCalibration& rig = aligner.calibration();
  const double z = aligner.rectifiedFocalPx() * aligner.baseline() / d;
  const cv::Rect r = maps->validOverlap;
  EXPECT_GT(r.area(), rig.imageSize.area() / 2);
  for (int y = r.y; y < r.y + r.height; y += 7) {
    for (int x = r.x; x < r.x + r.width; x += 7) {
      const cv::Vec3d ray = outputRay(rig, g->referencePassthrough(), {double(x), double(y)});
      const cv::Vec3d ground = ray * (z / g->planeNormal().dot(ray));
      w.reference =
          std::max(w.reference, cv::norm(sampled(maps->maps[0], x, y) - seenBy(rig, 0, ground)));
      for (int i = 1; i < rig.cameraCount(); ++i) {
        w.other =
            std::max(w.other, cv::norm(sampled(maps->maps[static_cast<std::size_t>(i)], x, y) -
                                       seenBy(rig, i, ground)));
      }
      ++w.samples;
    }
  }
  std::printf("d %.2f: worst reference %.4f px, other %.4f px over %d samples\n", d, w.reference,
              w.other, w.samples);
  return w;
}

RigAligner referenceAligner(const RigCalibration& rig, double passthroughMaxPx = 0.1) {
  RectifyOptions o;
  o.mode = AlignMode::kReference;
  o.referencePassthroughMaxPx = passthroughMaxPx;
  auto a = RigAligner::create(rig, o);
  EXPECT_TRUE(a.isOk()) << a.message();
  return std::move(a).value();
}

TEST(ReferenceGeometry, DistortedReferenceIsUndistortedAndOthersLandOnTheGroundPoint) {
  const RigAligner a = referenceAligner(makeRig(3));
  ASSERT_EQ(a.mode(), AlignMode::kReference);
  EXPECT_FALSE(a.referenceGeometry()->referencePassthrough());  // k1 = -0.12: pixels move
  for (const double d : {4.0, 11.3, 30.0}) {
    SCOPED_TRACE("d " + std::to_string(d));
    const Worst w = groundError(a, d);
    EXPECT_GT(w.samples, 3000);
    EXPECT_LT(w.reference, 0.05);
    EXPECT_LT(w.other, 0.05);
  }
}

TEST(ReferenceGeometry, NegligibleReferenceDistortionIsPassedThroughAndStillExact) {
  RigCalibration rig = makeRig(3);
  // k1 = 2e-4 at a normalised corner radius of ~0.5: about 0.02 px at the corners.
  rig.cameras[0].D = (cv::Mat_<double>(1, 5) << 2e-4, 0.0, 0.0, 0.0, 0.0);
  const RigAligner a = referenceAligner(rig);
  const ReferenceGeometry& g = *a.referenceGeometry();
  EXPECT_GT(g.referenceDistortionPx(), 0.005);
  EXPECT_LT(g.referenceDistortionPx(), kReferencePassthroughMaxPx);
  ASSERT_TRUE(g.referencePassthrough());
  auto maps = a.buildMaps(12.0);
  ASSERT_TRUE(maps);
  EXPECT_TRUE(maps->maps[0].isPassthrough());
  EXPECT_EQ(maps->maps[0].validRect(), cv::Rect(cv::Point(0, 0), rig.imageSize));
  const Worst w = groundError(a, 12.0);
  EXPECT_LT(w.reference, 1e-6);  // the raw pixel itself (1e-10: the test's own ray inversion)
  EXPECT_LT(w.other, 0.05);
}

TEST(ReferenceGeometry, AStrongReferenceLensKeptAsItIsWhenTheThresholdAllows) {
  const RigAligner a = referenceAligner(makeRig(2), 1000.0);
  ASSERT_TRUE(a.referenceGeometry()->referencePassthrough());
  const Worst w = groundError(a, 9.0);
  EXPECT_LT(w.other, 0.05);
}

TEST(ReferenceGeometry, PassthroughThresholdDecision) {
  CameraIntrinsics cam;
  cam.K = cv::Matx33d(800, 0, 319.5, 0, 800, 255.5, 0, 0, 1);
  const cv::Size size(640, 512);
  EXPECT_LT(undistortionDisplacementPx(cam, size), 1e-9);
  // Pure k1: a pixel at normalised radius r moves by f·|k1|·r³; the corner is furthest.
  const double k1 = 6e-4;
  cam.D = (cv::Mat_<double>(1, 5) << k1, 0, 0, 0, 0);
  const double r = std::hypot(319.5, 255.5) / 800.0;
  EXPECT_NEAR(undistortionDisplacementPx(cam, size), 800.0 * k1 * r * r * r, 2e-3);

  RigCalibration rig = makeRig(2);
  rig.cameras[0] = cam;  // ~0.064 px at the corners
  const double moved = undistortionDisplacementPx(cam, size);
  ASSERT_LT(moved, 0.1);
  ASSERT_GT(moved, 0.05);
  EXPECT_TRUE(referenceAligner(rig).referenceGeometry()->referencePassthrough());
  EXPECT_FALSE(referenceAligner(rig, 0.05).referenceGeometry()->referencePassthrough());
  rig.cameras[0].D.at<double>(0) = 1.2e-3;  // ~0.128 px
  EXPECT_FALSE(referenceAligner(rig).referenceGeometry()->referencePassthrough());

  // Passed through: the reference output is the input, bit for bit, 8 and 16 bit.
  rig.cameras[0].D.at<double>(0) = 0.0;
  auto maps = referenceAligner(rig).buildMaps(10.0);
  ASSERT_TRUE(maps);
  for (const int type : {CV_8UC1, CV_16UC1}) {
    cv::Mat src(size, type), dst(size, type, cv::Scalar(0));
    cv::randu(src, 0, type == CV_8UC1 ? 255 : 65535);
    FusedRectifyMap m = maps->maps[0];
    ASSERT_TRUE(m.useRemapper("fast", type).isOk());
    const uchar* before = dst.data;
    ASSERT_TRUE(m.apply(src, dst));
    EXPECT_EQ(dst.data, before);
    EXPECT_EQ(cv::norm(src, dst, cv::NORM_INF), 0.0);
  }
}

TEST(ReferenceGeometry, FastAndOpenCvRemappersRunTheMaps) {
  const RigAligner a = referenceAligner(makeRig(2));
  auto maps = a.buildMaps(8.0);
  ASSERT_TRUE(maps);
  cv::Mat src(a.outputSize(), CV_8UC1);
  cv::randu(src, 0, 255);
  cv::GaussianBlur(src, src, cv::Size(5, 5), 1.0);
  for (std::size_t c = 0; c < maps->maps.size(); ++c) {
    FusedRectifyMap fast = maps->maps[c], cvm = maps->maps[c];
    ASSERT_TRUE(fast.useRemapper("fast", CV_8UC1).isOk());
    ASSERT_TRUE(cvm.useRemapper("opencv", CV_8UC1).isOk());
    cv::Mat a1(src.size(), CV_8UC1), b1(src.size(), CV_8UC1);
    ASSERT_TRUE(fast.apply(src, a1));
    ASSERT_TRUE(cvm.apply(src, b1));
    EXPECT_LE(cv::norm(a1, b1, cv::NORM_INF), 1.0) << "camera " << c;
  }
}

// The tracker's direction: maps built at d_true + e show camera i's ground
// displaced by -e·shiftPerPixel against the reference (as in the rectified
// mode), to 2 % at the centre and 5 % at the corners of this rig.
TEST(ReferenceGeometry, ShiftPerPixelIsTheDisplacementOfADisparityError) {
  const RigAligner a = referenceAligner(makeRig(3));
  const ReferenceGeometry& g = *a.referenceGeometry();
  const double dTrue = 15.0, e = 0.5;
  for (int i = 1; i < 3; ++i) {
    const cv::Vec2d s = g.shiftPerPixel(i);
    EXPECT_NEAR(cv::norm(s), cv::norm(a.shiftPerPixel(i)), 0.05);
    for (const cv::Point2d u :
         {cv::Point2d(319.5, 255.5), cv::Point2d(40, 40), cv::Point2d(600, 470)}) {
      cv::Point2d used, v = u;
      ASSERT_TRUE(g.sourcePosition(i, u, dTrue + e, &used));
      // Solve map_true(v) = map_used(u) by Newton steps with a numerical Jacobian.
      for (int it = 0; it < 4; ++it) {
        cv::Point2d p, px, py;
        ASSERT_TRUE(g.sourcePosition(i, v, dTrue, &p));
        ASSERT_TRUE(g.sourcePosition(i, v + cv::Point2d(1, 0), dTrue, &px));
        ASSERT_TRUE(g.sourcePosition(i, v + cv::Point2d(0, 1), dTrue, &py));
        const cv::Matx22d j(px.x - p.x, py.x - p.x, px.y - p.y, py.y - p.y);
        const cv::Vec2d step = j.inv() * cv::Vec2d(used.x - p.x, used.y - p.y);
        v += cv::Point2d(step[0], step[1]);
      }
      const cv::Vec2d moved(v.x - u.x, v.y - u.y);
      const bool centre = u.x == 319.5;
      EXPECT_LT(cv::norm(moved + e * s), (centre ? 0.02 : 0.05) * e * cv::norm(s))
          << "camera " << i << " at " << u;
    }
  }
}

TEST(ReferenceGeometry, BadInputIsAnErrorThatSaysWhy) {
  const RigCalibration rig = makeRig(2);
  RectifyOptions o;
  o.mode = AlignMode::kReference;
  for (const double bad : {-0.1, std::nan("")}) {
    o.referencePassthroughMaxPx = bad;
    auto a = RigAligner::create(rig, o);
    ASSERT_FALSE(a.isOk());
    EXPECT_NE(a.message().find("passthrough threshold"), std::string::npos) << a.message();
  }
  RigCalibration broken = rig;
  broken.cameras[1].K(0, 0) = -5.0;
  auto b = ReferenceGeometry::create(broken, cv::Matx33d::eye(), 800.0, 0.12, {});
  ASSERT_FALSE(b.isOk());
  EXPECT_NE(b.message().find("M2"), std::string::npos) << b.message();
  EXPECT_FALSE(ReferenceGeometry::create(rig, cv::Matx33d::eye(), 0.0, 0.12, {}).isOk());
  EXPECT_FALSE(ReferenceGeometry::create(rig, cv::Matx33d::eye(), 800.0, 0.0, {}).isOk());
  auto notRotation = ReferenceGeometry::create(rig, cv::Matx33d::eye() * 2.0, 800.0, 0.12, {});
  ASSERT_FALSE(notRotation.isOk());
  EXPECT_NE(notRotation.message().find("not a rotation"), std::string::npos);
  const RigAligner a = referenceAligner(rig);
  EXPECT_EQ(a.buildMaps(std::nan("")), nullptr);
  EXPECT_EQ(a.buildMaps(INFINITY), nullptr);
  EXPECT_FALSE(
      FusedRectifyMap::fromFixedPoint(cv::Mat(4, 4, CV_32FC2), cv::Mat(4, 4, CV_16UC1), {4, 4})
          .isPassthrough());
  EXPECT_TRUE(
      FusedRectifyMap::fromFixedPoint(cv::Mat(4, 4, CV_32FC2), cv::Mat(4, 4, CV_16UC1), {4, 4})
          .empty());
  FusedRectifyMap p = FusedRectifyMap::passthrough({8, 8});
  EXPECT_FALSE(p.useRemapper("fastest", CV_8UC1).isOk());
  cv::Mat small(4, 4, CV_8UC1), dst(8, 8, CV_8UC1);
#ifdef NDEBUG
  EXPECT_FALSE(p.apply(small, dst));  // wrong source size: refused, dst untouched
#endif
}

}  // namespace
}  // namespace alignd
