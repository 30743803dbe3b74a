%YAML:1.0
---
# Calibration for config/fake-gige.yaml: the two fake GigE cameras of
# tools/fake-cameras (arv-fake-gv-camera-0.8), whose region is 512x512 Mono8.
# The fake cameras are not a real rig: this describes two parallel, identical,
# distortion-free cameras 0.1 m apart with f = 600 px, so the rectification is
# the identity and the alignment a plain shift by the disparity
# (d = f*B/Z = 60 px*m / Z). For a real rig use the output of
# cv::stereoCalibrate (see config/calibration-example.yml for every field).
image_width: 512
image_height: 512
M1: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 600., 0., 256., 0., 600., 256., 0., 0., 1. ]
D1: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ 0., 0., 0., 0., 0. ]
M2: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 600., 0., 256., 0., 600., 256., 0., 0., 1. ]
D2: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ 0., 0., 0., 0., 0. ]
# Camera 1 relative to camera 0: no rotation, 0.1 m along x.
R: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 1., 0., 0., 0., 1., 0., 0., 0., 1. ]
T: !!opencv-matrix
   rows: 3
   cols: 1
   dt: d
   data: [ -0.1, 0., 0. ]
