# Aravis against real arv-fake-gv-camera-0.8 processes (package aravis-tools)
# on 127.0.0.1 and 127.0.0.2, in the test's own network namespace
# (fake_gige_rig.h). Skips, saying why, where the fake camera is missing or no
# namespace can be made.
if(TARGET alignd_driver_aravis)
  alignd_add_gtest(test_aravis_source
    SOURCES aravis_source_test.cpp
    LIBS alignd::drivers alignd::driver_aravis alignd::pairing
    # Not in the TSan stage: libaravis and GLib are not built with TSan, and
    # under it the fake cameras' streams slow to a few frames a minute.
    LABELS "integration"
    TIMEOUT 300)

  # The real alignd binary on the two fake cameras.
  alignd_add_gtest(test_alignd_fake_gige
    SOURCES alignd_fake_gige_test.cpp
    LIBS alignd::storage alignd::test_support
    LABELS "integration"
    TIMEOUT 300)
  add_dependencies(test_alignd_fake_gige alignd)
endif()

if(TARGET alignd_driver_aravis)
  # config/fake-gige.yaml as shipped, and camera faults (a camera that stops
  # answering, incomplete frames), read through the health socket.
  alignd_add_gtest(test_alignd_camera_faults
    SOURCES alignd_camera_faults_test.cpp
    LIBS alignd::storage alignd::test_support nlohmann_json::nlohmann_json
    LABELS "integration"
    TIMEOUT 400)
  add_dependencies(test_alignd_camera_faults alignd)
  if(TARGET PkgConfig::GPIOD)
    target_compile_definitions(test_alignd_camera_faults PRIVATE ALIGND_TEST_HAVE_GPIO)
  endif()
endif()
