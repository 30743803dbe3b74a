# Reliability end to end: the real alignd binary killed, starved of space and
# fed bad input.
alignd_add_gtest(test_reliability_crash
  SOURCES crash_consistency_test.cpp
  LIBS alignd::storage alignd::test_support opencv_imgcodecs
  LABELS "integration"
  TIMEOUT 600)
add_dependencies(test_reliability_crash alignd alignd-simulate)

alignd_add_gtest(test_reliability_disk_full
  SOURCES disk_full_e2e_test.cpp
  LIBS alignd::storage alignd::test_support opencv_imgcodecs nlohmann_json::nlohmann_json
  LABELS "integration"
  TIMEOUT 600)
add_dependencies(test_reliability_disk_full alignd alignd-simulate alignctl)

alignd_add_gtest(test_reliability_bad_input
  SOURCES bad_input_test.cpp
  LIBS alignd::storage alignd::test_support opencv_imgcodecs
  LABELS "integration"
  TIMEOUT 600)
add_dependencies(test_reliability_bad_input alignd alignd-simulate)

# Soak: many frame sets through the real alignd replay (short by default;
# ALIGND_SOAK_SETS/WIDTH/HEIGHT for the long form, see README.md here).
alignd_add_gtest(test_reliability_soak
  SOURCES soak_test.cpp
  LIBS alignd::storage alignd::test_support opencv_imgcodecs nlohmann_json::nlohmann_json
  LABELS "soak;integration"
  TIMEOUT 7200)
add_dependencies(test_reliability_soak alignd alignd-simulate)

# Overload: a writer slowed by injected delay behind a paced capture.
alignd_add_gtest(test_reliability_overload
  SOURCES overload_test.cpp
  LIBS alignd::pipeline alignd::storage alignd::test_support opencv_imgcodecs
       nlohmann_json::nlohmann_json
  LABELS "integration"
  TIMEOUT 600)
add_dependencies(test_reliability_overload alignd alignd-simulate)
