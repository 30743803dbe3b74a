# Storage: session directories, lossless frame files, the index. Knows nothing of cameras.
# libtiff writes the TIFF frames (baseline TIFF, uncompressed or deflate/zstd);
# PGM is written by hand, PNG through OpenCV's encoder. spdlog: one line per
# state change (storage_full, resumed, error), never one per frame.
find_package(TIFF REQUIRED)
add_library(alignd_storage STATIC
  session_writer.cpp)
add_library(alignd::storage ALIAS alignd_storage)
target_link_libraries(alignd_storage PUBLIC alignd::core opencv_core opencv_imgproc opencv_imgcodecs
                      PRIVATE TIFF::TIFF spdlog::spdlog)
alignd_set_warnings(alignd_storage)
