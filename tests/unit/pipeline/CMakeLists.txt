alignd_add_gtest(test_pairing
  SOURCES frame_pairer_test.cpp
  LIBS alignd::pairing
  LABELS "unit")
