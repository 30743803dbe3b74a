# tests of storage
# libtiff reads back the TIFF frames the writer makes without it.
find_package(TIFF REQUIRED)
alignd_add_gtest(test_storage
  SOURCES session_writer_test.cpp png_encoder_test.cpp
  LIBS alignd::storage opencv_imgcodecs opencv_imgproc TIFF::TIFF
  LABELS "unit")
