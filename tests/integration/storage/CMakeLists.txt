# Storage against a real, small filesystem: a tmpfs the test mounts (needs root
# or CAP_SYS_ADMIN; the tests skip with the reason otherwise).
alignd_add_gtest(test_storage_disk_full
  SOURCES disk_full_test.cpp
  LIBS alignd::storage opencv_imgcodecs
  LABELS "integration")
