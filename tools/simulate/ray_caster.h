#pragma once

#include <cstdint>
#include <vector>

#include <opencv2/core.hpp>

#include "daemon/align/calibration.h"
#include "tools/simulate/ground_scene.h"

namespace alignd::sim {

// Where the rig is: camera 0's centre in the world (z up, metres) and the
// rotation from camera 0's frame to the world. The other cameras follow
// rigidly through the calibration's (R, T).
struct RigPose {
  cv::Matx33d worldFromCam0 = cv::Matx33d::eye();
  cv::Vec3d cam0Position;

  // Camera 0 looking straight down from (x, y, altitude), image x along world
  // x and image y along world -y, then turned by a small rotation whose
  // rotation vector in camera 0's axes is (rollDeg, pitchDeg, yawDeg) degrees
  // (about image x, image y and the optical axis).
  static RigPose nadir(double x, double y, double altitudeM, double rollDeg = 0.0,
                       double pitchDeg = 0.0, double yawDeg = 0.0);
};

// A chessboard target: `cols` x `rows` inner corners of `squareM` squares,
// with a white margin of one square around the squares. Board coordinates
// put inner corner (i, j) at (j·squareM, i·squareM, 0), as calibration tools
// list object points.
struct ChessboardSpec {
  int cols = 9;
  int rows = 6;
  double squareM = 0.02;
};

// A printed planar target given as an image: texel (u, v) of `albedo`
// (CV_32F, values in [0, 1]) covers board coordinates [u·texelM, (u+1)·texelM)
// x [v·texelM, (v+1)·texelM) on the plane z = 0, and a white margin of
// `marginM` surrounds it. A ray sees the texture averaged over its sample's
// footprint (a sensor integrates over its pixel), exactly, from a summed-area
// table: edges on texel boundaries stay in place at any texel size, and one
// ray per pixel already gives area-sampled edges (the chessboard above is
// point-sampled).
struct TexturedBoardSpec {
  cv::Mat albedo;
  double texelM = 0.0002;
  double marginM = 0.0;
};

// The pose of the board in camera 0's frame: x_cam0 = R·x_board + t.
struct BoardPose {
  cv::Matx33d R = cv::Matx33d::eye();
  cv::Vec3d t;
};

// The viewing rays of raw (distorted) pixel positions of camera `camera` in
// camera 0's frame, through the camera's true intrinsics and distortion: the
// exact model the ray caster renders with. Each ray is R_c^T·(x, y, 1) for
// the undistorted normalised point (x, y) (not unit length). The camera's
// centre in camera 0's frame is -R_c^T·T_c.
std::vector<cv::Vec3d> pixelRaysInCam0(const RigCalibration& rig, int camera,
                                       const std::vector<cv::Point2d>& pixels);

// Where the ray centre + t·dir meets the plane n·X = distance (t > 0), or
// false when it runs parallel to it or away from it.
bool intersectPlane(const cv::Vec3d& centre, const cv::Vec3d& dir, const cv::Vec3d& normal,
                    double distance, cv::Vec3d* point);

// Photometric response of one camera (gain and offset against camera 0).
struct CameraResponse {
  double gain = 1.0;
  double offsetDn8 = 0.0;  // offset in 8-bit DN (scaled for 16-bit output)
};

struct RenderSettings {
  int bits = 8;                          // 8 (CV_8U) or 16 (CV_16U)
  double noiseSigmaDn = 0.0;             // Gaussian sensor noise, in DN of the output depth
  std::uint64_t noiseSeed = 0;           // with the frame key and camera: the noise pattern
  std::vector<CameraResponse> response;  // per camera; missing = identity
};

// Renders the cameras of a calibrated rig by exact ray casting: every output
// pixel averages supersample x supersample rays, each undistorted through the
// camera's true intrinsics and distortion, rotated into the world and
// intersected with the scene. The rays of every pixel are computed once, at
// construction (cv::undistortPoints on the pixel grid; sub-pixel rays follow
// from the local derivative of the ray field, exact to ~1e-6 px for smooth
// distortion).
//
// Thread safety: immutable after construction; render calls may run from any
// thread and use cv::parallel_for_ inside. Owns its ray tables (~36 bytes per
// pixel per camera).
class RayCaster {
 public:
  RayCaster(const RigCalibration& rig, int supersample = 2);

  // The rig over the ground scene.
  cv::Mat renderGround(int camera, const RigPose& pose, const GroundScene& scene,
                       const RenderSettings& settings, std::uint64_t frameKey) const;
  // 255 where the centre ray of the pixel meets the ground, 0 where a tree.
  cv::Mat groundMask(int camera, const RigPose& pose, const GroundScene& scene) const;
  // A chessboard in front of the rig (grey textured background behind it).
  cv::Mat renderChessboard(int camera, const BoardPose& board, const ChessboardSpec& spec,
                           const RenderSettings& settings, std::uint64_t frameKey) const;
  // A textured board (e.g. a ChArUco target) in front of the rig, on the same
  // wall.
  cv::Mat renderTexturedBoard(int camera, const BoardPose& board, const TexturedBoardSpec& spec,
                              const RenderSettings& settings, std::uint64_t frameKey) const;

  // Camera i's centre in camera 0's frame.
  const cv::Vec3d& centreInCam0(int camera) const { return cameras_[camera].centre; }
  const RigCalibration& rig() const { return rig_; }
  int supersample() const { return supersample_; }

 private:
  struct CameraRays {
    cv::Vec3d centre;      // in camera 0's frame
    double focalPx = 1.0;  // for the sample footprint
    std::vector<cv::Vec<float, 9>>
        rays;  // per pixel: dir, d(dir)/du, d(dir)/dv in camera 0's frame
  };

  // Scene: int hit(origin, dir, double* t) (a surface id), and
  // double coarse(surface, point, spacing, split), fine(...), whose clamped
  // sum is the albedo. The coarse part is evaluated once per pixel.
  template <typename Scene>
  cv::Mat cast(int camera, const cv::Matx33d& rotation, const cv::Vec3d& position,
               const Scene& scene, const RenderSettings& settings, std::uint64_t frameKey) const;

  RigCalibration rig_;
  int supersample_;
  std::vector<CameraRays> cameras_;
};

}  // namespace alignd::sim
