# Storage: session directories, lossless frame files, the index. Knows nothing of cameras.
# libtiff writes the TIFF frames (baseline TIFF, uncompressed or deflate/zstd);
# PGM is written by hand, PNG (frames and previews) through libpng: not through
# OpenCV's imgcodecs, which would bring its ~240 libraries (GDAL, ...) into the
# daemon. spdlog: one line per state change (storage_full, resumed, error),
# never one per frame.
find_package(TIFF REQUIRED)
find_package(PNG REQUIRED)
find_package(ZLIB REQUIRED)
add_library(alignd_storage STATIC
  png_encoder.cpp
  session_writer.cpp)
add_library(alignd::storage ALIAS alignd_storage)
target_link_libraries(alignd_storage PUBLIC alignd::core opencv_core opencv_imgproc
                      PRIVATE TIFF::TIFF PNG::PNG ZLIB::ZLIB spdlog::spdlog)
alignd_set_warnings(alignd_storage)
