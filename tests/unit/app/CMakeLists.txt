alignd_add_gtest(test_config
  SOURCES daemon_config_test.cpp
  LIBS alignd::app
  LABELS "unit")
