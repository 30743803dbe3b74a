# Storage: session directories, lossless frame files, the index. Knows nothing of cameras.
add_library(alignd_storage STATIC
  session_writer.cpp)
add_library(alignd::storage ALIAS alignd_storage)
target_link_libraries(alignd_storage PUBLIC alignd::core opencv_core opencv_imgproc opencv_imgcodecs)
alignd_set_warnings(alignd_storage)
