# Health integration tests: a real HealthServer on real sockets; the built
# alignd, alignctl and alignd-simulate end to end; sd_notify with the test as
# systemd; the unit file through systemd-analyze.
alignd_add_gtest(test_health_server
  SOURCES health_server_test.cpp
  LIBS alignd::health
  LABELS "integration;threads")

alignd_add_gtest(test_health_daemon
  SOURCES daemon_health_test.cpp sd_notify_test.cpp systemd_unit_test.cpp
  LIBS nlohmann_json::nlohmann_json alignd::test_support
  LABELS "integration"
  TIMEOUT 600)
target_include_directories(test_health_daemon PRIVATE ${PROJECT_SOURCE_DIR})
# The end-to-end tests run these binaries (found through ALIGND_BINARY_DIR).
add_dependencies(test_health_daemon alignd alignctl alignd-simulate)
