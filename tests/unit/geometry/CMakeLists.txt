# Geometry against ground truth: the fused maps of the simulator's reference
# rig checked with the ray caster's model, the example calibration, SSIM.
alignd_add_gtest(test_geometry
  SOURCES fused_map_ground_test.cpp example_calibration_test.cpp progress_line_test.cpp
  LIBS alignd::eval alignd::sim alignd::align opencv_imgproc
  LABELS "unit")
alignd_add_gtest(test_eval
  SOURCES session_eval_test.cpp
  LIBS alignd::eval alignd::sim alignd::storage alignd::align opencv_imgcodecs
       nlohmann_json::nlohmann_json
  LABELS "unit")
