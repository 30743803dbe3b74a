alignd_add_gtest(test_core
  SOURCES frame_pool_test.cpp spsc_queue_test.cpp realtime_test.cpp clock_jump_test.cpp
  LIBS alignd::core
  LABELS "unit;threads")
