# Tests of disparity tracking and per-frame quality (daemon/align), on
# synthetic textures shifted by exact sub-pixel amounts and on pairs rendered
# by the flight simulator through the real fused maps.
alignd_add_gtest(test_tracking
  SOURCES disparity_tracker_test.cpp quality_test.cpp swap_latency_test.cpp
  LIBS alignd::tracking alignd::align alignd::sim opencv_imgproc
  LABELS "unit")

# alignd-calibrate end to end on chessboards rendered by alignd-simulate.
alignd_add_gtest(test_calibrate_tool
  SOURCES calibrate_tool_test.cpp
  LIBS alignd::align alignd::test_support opencv_imgproc opencv_imgcodecs
  LABELS "integration"
  TIMEOUT 600)
add_dependencies(test_calibrate_tool alignd-calibrate alignd-simulate)
