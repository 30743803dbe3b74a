# Replay end to end: the real alignd and alignd-simulate binaries, real files.
alignd_add_gtest(test_replay_e2e
  SOURCES replay_e2e_test.cpp
  LIBS alignd::storage alignd::test_support opencv_imgcodecs
  LABELS "integration;threads"
  TIMEOUT 600)
add_dependencies(test_replay_e2e alignd alignd-simulate)
