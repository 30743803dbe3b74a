alignd_add_gtest(test_health
  SOURCES watchdog_policy_test.cpp systemd_notifier_test.cpp status_view_test.cpp service_log_test.cpp
    process_cost_test.cpp
  LIBS alignd::health alignd::ctl
  LABELS "unit;threads")
