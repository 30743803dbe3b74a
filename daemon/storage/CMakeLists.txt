# Storage: session directories, lossless frame files, the index. Knows nothing of cameras.
# TIFF frames (baseline, one strip) and PGM are written by hand, their
# deflate/zstd strips through libdeflate and libzstd (libtiff allocates its
# state per file); PNG (frames and previews) through libpng: not through
# OpenCV's imgcodecs, which would bring its ~240 libraries (GDAL, ...) into the
# daemon. spdlog: one line per state change (storage_full, resumed, error),
# never one per frame.
find_package(PNG REQUIRED)
find_package(ZLIB REQUIRED)
pkg_check_modules(ZSTD REQUIRED IMPORTED_TARGET GLOBAL libzstd)
pkg_check_modules(LIBDEFLATE REQUIRED IMPORTED_TARGET GLOBAL libdeflate)
add_library(alignd_storage STATIC
  frame_metadata.cpp
  index_columns.cpp
  png_encoder.cpp
  session_writer.cpp
  tiff_encoder.cpp)
add_library(alignd::storage ALIAS alignd_storage)
target_link_libraries(alignd_storage PUBLIC alignd::core opencv_core opencv_imgproc
                      PRIVATE PNG::PNG ZLIB::ZLIB PkgConfig::ZSTD PkgConfig::LIBDEFLATE
                              spdlog::spdlog)
alignd_set_warnings(alignd_storage)
