# The Debian package (cpack -G DEB of this build directory) and the session
# provenance file, against the real binaries.
alignd_add_gtest(test_package
  SOURCES package_test.cpp
  LIBS alignd::test_support
  LABELS "integration;package"
  TIMEOUT 600)
target_compile_definitions(test_package PRIVATE
  ALIGND_TEST_BUILD_DIR="${PROJECT_BINARY_DIR}"
  ALIGND_TEST_CPACK="${CMAKE_CPACK_COMMAND}"
  ALIGND_TEST_VERSION="${PROJECT_VERSION}"
  ALIGND_TEST_PREFIX="${CMAKE_INSTALL_PREFIX}"
  ALIGND_TEST_CROSS_DEPENDS="${ALIGND_DEB_CROSS_DEPENDS}")
add_dependencies(test_package alignd alignctl alignd-simulate alignd-eval alignd-calibrate
                 alignd-compare)

alignd_add_gtest(test_provenance
  SOURCES provenance_test.cpp
  LIBS alignd::test_support nlohmann_json::nlohmann_json
  LABELS "integration"
  TIMEOUT 600)
add_dependencies(test_provenance alignd alignd-simulate)
