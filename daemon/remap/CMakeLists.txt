# Bilinear remap on OpenCV's fixed-point maps: the cv::remap reference and a
# SIMD kernel (Google Highway, runtime dispatch) that gives the same result.
# Depends on OpenCV core/imgproc, Highway and core's Status only.
find_package(hwy REQUIRED)

add_library(alignd_remap STATIC
  remapper.cpp
  opencv_remapper.cpp
  fast_remapper.cpp
  remap_plan.cpp
  remap_offset.cpp
  remap_kernel.cpp)
add_library(alignd::remap ALIAS alignd_remap)
target_include_directories(alignd_remap PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(alignd_remap PUBLIC opencv_core opencv_imgproc PRIVATE hwy::hwy)
alignd_set_warnings(alignd_remap)
# The kernel is the hot path: keep it optimised in Debug builds too, so tests
# and profiles of a Debug daemon see the real code paths at useful speed.
set_source_files_properties(remap_kernel.cpp PROPERTIES COMPILE_OPTIONS "-O2")
# The 16-bit path reproduces cv::remap's float arithmetic operation by
# operation; a fused multiply-add rounds once instead of twice and changes the
# result, so the compiler may not contract (GCC does by default, even in ISO mode).
target_compile_options(alignd_remap PRIVATE -ffp-contract=off)
