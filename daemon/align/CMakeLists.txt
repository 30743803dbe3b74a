# Alignment: calibration I/O, rectification, fused maps. Knows nothing of cameras.
add_library(alignd_align STATIC
  calibration.cpp
  disparity_derivative.cpp
  fused_map.cpp
  reference_geometry.cpp
  rig_aligner.cpp)
add_library(alignd::align ALIAS alignd_align)
target_link_libraries(alignd_align PUBLIC alignd::core alignd::remap opencv_core opencv_imgproc opencv_calib3d)
alignd_set_warnings(alignd_align)

# Disparity tracking and per-frame quality: measured from aligned images.
add_library(alignd_tracking STATIC
  disparity_tracker.cpp
  quality.cpp)
add_library(alignd::tracking ALIAS alignd_tracking)
# FFTW (single precision) for the tracker's DFTs: planned once, executed without allocating.
pkg_check_modules(FFTW3F REQUIRED IMPORTED_TARGET GLOBAL fftw3f)
target_link_libraries(alignd_tracking PUBLIC alignd::core opencv_core opencv_imgproc
                      PRIVATE PkgConfig::FFTW3F)
alignd_set_warnings(alignd_tracking)
