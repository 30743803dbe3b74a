alignd_add_gtest(test_config
  SOURCES daemon_config_test.cpp
  LIBS alignd::app
  LABELS "unit")

# Every file in config/ through the config parser, the source registry and the
# GPIO trigger's section parser (no device opened).
alignd_add_gtest(test_shipped_configs
  SOURCES shipped_configs_test.cpp
  LIBS alignd::app
  LABELS "unit")

# Raw frame storage and the checks of `alignd replay --session` (real sessions
# in a temporary directory, the shipped example calibration).
alignd_add_gtest(test_session_replay
  SOURCES session_replay_test.cpp
  LIBS alignd::app opencv_imgcodecs
  LABELS "unit")
