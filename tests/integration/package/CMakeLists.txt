# The Debian package (cpack -G DEB of this build directory) and the session
# provenance file, against the real binaries.
alignd_add_gtest(test_package
  SOURCES package_test.cpp
  LIBS alignd::test_support
  LABELS "integration;package"
  TIMEOUT 600
  # cpack of this build directory (and the install test's Debian root): one at a time.
  RESOURCE_LOCK alignd_package)
target_compile_definitions(test_package PRIVATE
  ALIGND_TEST_BUILD_DIR="${PROJECT_BINARY_DIR}"
  ALIGND_TEST_CPACK="${CMAKE_CPACK_COMMAND}"
  ALIGND_TEST_VERSION="${PROJECT_VERSION}"
  ALIGND_TEST_PREFIX="${CMAKE_INSTALL_PREFIX}"
  ALIGND_TEST_CROSS_DEPENDS="${ALIGND_DEB_CROSS_DEPENDS}")
add_dependencies(test_package alignd alignctl alignd-simulate alignd-eval alignd-calibrate
                 alignd-compare)

# apt-get install of the package in a fresh Debian 12 root (label package only:
# the release stage of tools/test runs it, the sanitizer stages do not).
execute_process(COMMAND dpkg --print-architecture OUTPUT_VARIABLE alignd_deb_arch
                OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET)
set(ALIGND_TEST_DEBIAN_MIRROR "http://deb.debian.org/debian" CACHE STRING
    "Debian archive for the package install test's root")
alignd_add_gtest(test_package_install
  SOURCES apt_install_test.cpp
  LIBS alignd::test_support
  LABELS "package"
  TIMEOUT 1200
  RESOURCE_LOCK alignd_package
  COST 120)
target_compile_definitions(test_package_install PRIVATE
  ALIGND_TEST_BUILD_DIR="${PROJECT_BINARY_DIR}"
  ALIGND_TEST_CPACK="${CMAKE_CPACK_COMMAND}"
  ALIGND_TEST_VERSION="${PROJECT_VERSION}"
  ALIGND_TEST_PREFIX="${CMAKE_INSTALL_PREFIX}"
  ALIGND_TEST_DEB_ARCH="${alignd_deb_arch}"
  ALIGND_TEST_DEBIAN_MIRROR="${ALIGND_TEST_DEBIAN_MIRROR}")
add_dependencies(test_package_install alignd alignctl alignd-simulate alignd-eval
                 alignd-calibrate alignd-compare)

alignd_add_gtest(test_provenance
  SOURCES provenance_test.cpp
  LIBS alignd::test_support nlohmann_json::nlohmann_json
  LABELS "integration"
  TIMEOUT 600)
add_dependencies(test_provenance alignd alignd-simulate)
