# tests of storage
alignd_add_gtest(test_storage
  SOURCES session_writer_test.cpp png_encoder_test.cpp
  LIBS alignd::storage opencv_imgcodecs opencv_imgproc
  LABELS "unit")
