# Zero allocation on the frame path: the real Pipeline, ReplaySource and
# SessionWriter in-process, with the global allocation functions replaced by
# counting ones. Not built under a sanitizer: ASan/TSan replace the same
# functions.
if(ALIGND_SANITIZE STREQUAL "")
  alignd_add_gtest(test_frame_path_alloc
    SOURCES frame_path_alloc_test.cpp
    LIBS alignd::pipeline alignd::align alignd::storage alignd::driver_replay alignd::test_support
         opencv_imgcodecs
    LABELS "integration"
    TIMEOUT 600)
  add_dependencies(test_frame_path_alloc alignd-simulate)
endif()
