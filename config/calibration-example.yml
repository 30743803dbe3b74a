%YAML:1.0
---
# Example rig calibration for alignd: the reference rig of the synthetic flights
# (alignd-simulate writes exactly this rig as calibration.yml).
#
#   two 1280x1024 mono NIR cameras, 5.3 um pixels, 50 mm lenses
#   (f = 50 mm / 5.3 um = 9434 px), camera 1 0.15 m to the right of camera 0,
#   a relative rotation of a few tenths of a degree, focal lengths 0.3 % apart,
#   principal points a few pixels off centre, mild barrel distortion
#   (about 2 px at the corners). After rectification f = 10110 px, so the
#   disparity of flat ground is d = f*B/Z = 1517 px*m / Z: 25.3 px at 60 m,
#   15.2 px at 100 m, 12.6 px at 120 m.
#
# Format: OpenCV FileStorage (YAML, or XML with the same names), the names
# OpenCV's stereo_calib sample writes (cv::stereoCalibrate's outputs), so a
# calibration made with OpenCV, ROS (camera_calibration) or MATLAB exports
# loads as it is. Any other keys (R1 R2 P1 P2 Q E F, rms, dates) are ignored:
# alignd computes its own rectification. The sample's two-file form
# (intrinsics.yml: M1 D1 M2 D2; extrinsics.yml: R T ...) is accepted as well;
# the image size may then be in either file.
#
# Every value is checked at start; a bad one stops alignd with a message that
# names this file, the field and the reason.

# Image size in pixels of every camera (all cameras of a rig share it). The
# frames a source delivers must have this size. Also accepted:
#   imageSize: [ 1280, 1024 ]     (how FileStorage writes a cv::Size)
# Required: OpenCV's stereo_calib sample does not write it, add it by hand.
image_width: 1280
image_height: 1024

# M1: camera 0's camera matrix (the reference camera, the one every other
# camera is aligned to), 3x3, row by row:
#   [ fx  s  cx ]   fx, fy: focal lengths in pixels (must be > 0)
#   [ 0  fy  cy ]   cx, cy: principal point in pixels (within the image,
#   [ 0   0   1 ]           give or take a quarter of its size); s: skew (0)
# K1 is accepted as another name for M1 (K2 for M2, ...).
M1: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 9.4198113207547176e+03, 0., 6.4270000000000005e+02, 0.,
       9.4216981132075471e+03, 5.0939999999999998e+02, 0., 0., 1. ]

# D1: camera 0's distortion coefficients in OpenCV's order
#   k1 k2 p1 p2 [k3 [k4 k5 k6 [s1 s2 s3 s4 [tx ty]]]]
# as a 1xN or Nx1 matrix with N = 4, 5, 8, 12 or 14 (radial k, tangential p,
# thin prism s, tilt t). Here: k1 = -0.35, k2 = 1.5, small tangential terms.
D1: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ -3.4999999999999998e-01, 1.5000000000000000e+00,
       2.0000000000000001e-04, -1.0000000000000000e-04, 0. ]

# M2, D2: camera 1's camera matrix and distortion, as M1 and D1.
M2: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 9.4481132075471705e+03, 0., 6.3489999999999998e+02, 0.,
       9.4490566037735844e+03, 5.1529999999999995e+02, 0., 0., 1. ]
D2: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ -2.8000000000000003e-01, 9.0000000000000002e-01,
       -1.4999999999999999e-04, 2.5000000000000001e-04, 0. ]

# R, T: camera 1's pose relative to camera 0 as cv::stereoCalibrate returns
# it: a point X0 in camera 0's frame is X1 = R*X0 + T in camera 1's frame.
# R: a 3x3 rotation matrix (orthonormal, det +1), or a 3x1 Rodrigues vector
#    in radians. Here the rotation vector (0.3, -0.2, 0.4) degrees.
# T: 3x1 or 1x3, in metres (the unit of the calibration board's squares;
#    altitudes are in the same unit). T = -R*C, with C = (0.15, 0.002,
#    -0.001) m camera 1's centre in camera 0's frame: 0.15 m to the right.
#    The baseline |T| must not be zero.
R: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 9.9996953848226744e-01, -6.9903526765970172e-03,
       -3.4723301999991197e-03, 6.9720757659575061e-03,
       9.9996192310283438e-01, -5.2480952730509529e-03,
       3.5088840212781419e-03, 5.2237260588649387e-03,
       9.9998020001347387e-01 ]
T: !!opencv-matrix
   rows: 3
   cols: 1
   dt: d
   data: [ -1.4998492239718694e-01, -3.0509833063723456e-03,
       4.6320014470402262e-04 ]

# A third or further camera k (k = 3, 4, ... in file numbering; camera k-1 in
# alignd's, e.g. cam2) adds Mk and Dk as above, and its pose relative to
# camera 0 (file camera 1) as R_1k and T_1k (X_k = R_1k*X0 + T_1k), e.g.
#   M3: !!opencv-matrix ...
#   D3: !!opencv-matrix ...
#   R_13: !!opencv-matrix ...
#   T_13: !!opencv-matrix ...
# Up to 16 cameras; the numbering must have no gaps.
