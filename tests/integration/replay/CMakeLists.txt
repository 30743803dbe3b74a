# Replay end to end: the real alignd and alignd-simulate binaries, real files.
alignd_add_gtest(test_replay_e2e
  SOURCES replay_e2e_test.cpp
  LIBS alignd::storage alignd::test_support opencv_imgcodecs nlohmann_json::nlohmann_json
  LABELS "integration;threads"
  TIMEOUT 600)
add_dependencies(test_replay_e2e alignd alignd-simulate alignd-eval)

# Disparity tracking and per-set quality end to end (climbing flight, real alignd-eval).
alignd_add_gtest(test_tracking_e2e
  SOURCES tracking_e2e_test.cpp
  LIBS alignd::storage alignd::test_support nlohmann_json::nlohmann_json
  LABELS "integration"
  TIMEOUT 600)
add_dependencies(test_tracking_e2e alignd alignd-simulate alignd-eval)

# Reference-geometry mode end to end: both output geometries on one flat-ground
# flight, each measured by the real alignd-eval in its own frame.
alignd_add_gtest(test_reference_mode_e2e
  SOURCES reference_mode_e2e_test.cpp
  LIBS alignd::test_support nlohmann_json::nlohmann_json
  LABELS "integration"
  TIMEOUT 600)
add_dependencies(test_reference_mode_e2e alignd alignd-simulate alignd-eval)

# Raw frames stored and re-aligned bit for bit (`alignd replay --store-raw`, then
# `alignd replay --session`): the real alignd and alignd-simulate binaries.
alignd_add_gtest(test_realign_e2e
  SOURCES realign_e2e_test.cpp
  LIBS alignd::storage alignd::align alignd::test_support nlohmann_json::nlohmann_json
  LABELS "integration"
  TIMEOUT 600)
add_dependencies(test_realign_e2e alignd alignd-simulate)

# The replay decode module: alignd links neither imgcodecs nor videoio (readelf,
# ldd); PGM replays without the module; video and PNG need it and name its path
# when it cannot be loaded.
alignd_add_gtest(test_replay_decoder_e2e
  SOURCES replay_decoder_e2e_test.cpp
  LIBS alignd::test_support
  LABELS "integration"
  TIMEOUT 600)
add_dependencies(test_replay_decoder_e2e alignd alignd-simulate alignd_replay_decode)
