# Tests of daemon/align: calibration I/O, fused maps, rig alignment.
alignd_add_gtest(test_align
  SOURCES calibration_test.cpp fused_map_test.cpp rig_aligner_test.cpp reference_geometry_test.cpp
          disparity_derivative_test.cpp
  LIBS alignd::align opencv_imgproc opencv_calib3d
  LABELS "unit")
