# Tests of daemon/pipeline/planner: the disparity planner and the shared,
# retired-off-thread references its plans hold.
alignd_add_gtest(test_planner
  SOURCES disparity_planner_test.cpp shared_ref_test.cpp
  LIBS alignd::planner opencv_imgproc opencv_calib3d
  LABELS "unit;threads")
