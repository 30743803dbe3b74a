# Storage against a real, small filesystem: a tmpfs the test mounts (needs root
# or CAP_SYS_ADMIN; the tests skip with the reason otherwise).
alignd_add_gtest(test_storage_disk_full
  SOURCES disk_full_test.cpp
  LIBS alignd::storage opencv_imgcodecs
  LABELS "integration")

# The TIFF frames' EXIF/GPS/XMP read back by exiftool (libimage-exiftool-perl),
# and exiftool's validation of the files; skips without exiftool.
alignd_add_gtest(test_tiff_metadata
  SOURCES tiff_metadata_test.cpp
  LIBS alignd::storage alignd::test_support opencv_imgcodecs nlohmann_json::nlohmann_json
  LABELS "integration")
