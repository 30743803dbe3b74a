# Remap kernels against cv::remap on the same fixed-point maps (every SIMD
# target this CPU runs, through Highway's target mask), and behind
# FusedRectifyMap::apply on the simulator's reference rig.
find_package(hwy REQUIRED)
alignd_add_gtest(test_remap
  SOURCES remap_test.cpp
  LIBS alignd::remap alignd::align alignd::sim opencv_calib3d hwy::hwy
  LABELS "unit")  # its threads are OpenCV's (TBB, not TSan-instrumented)

# A disparity offset at remap time: the fast kernel against cv::remap on the
# shifted map, both depths.
alignd_add_gtest(test_remap_offset
  SOURCES remap_offset_test.cpp
  LIBS alignd::remap opencv_calib3d hwy::hwy
  LABELS "unit")
