# Alignment: calibration I/O, rectification, fused maps. Knows nothing of cameras.
add_library(alignd_align STATIC
  calibration.cpp
  fused_map.cpp
  rig_aligner.cpp)
add_library(alignd::align ALIAS alignd_align)
target_link_libraries(alignd_align PUBLIC alignd::core opencv_core opencv_imgproc opencv_calib3d)
alignd_set_warnings(alignd_align)
