alignd_add_gtest(test_faults
  SOURCES fault_injection_test.cpp
  LIBS alignd::faults
  LABELS "unit")
