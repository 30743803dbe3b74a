# tests of drivers
alignd_add_gtest(test_replay_source
  SOURCES replay_source_test.cpp pgm_reader_test.cpp
  LIBS alignd::driver_replay opencv_imgcodecs opencv_imgproc opencv_videoio
  LABELS "unit;threads")

# V4L2 and GPIO driver logic on the host (the kernel-driver tests run in a VM:
# tests/integration/vm).
if(TARGET alignd_driver_v4l2)
  set(_v4l2_gpio_libs "")
  if(TARGET alignd_driver_gpio)
    set(_v4l2_gpio_libs alignd::driver_gpio)
  endif()
  alignd_add_gtest(test_v4l2_gpio
    SOURCES v4l2_gpio_test.cpp
    LIBS alignd::drivers alignd::driver_v4l2 alignd::trigger_log ${_v4l2_gpio_libs} opencv_core
    LABELS "unit;threads")
  if(TARGET alignd_driver_gpio)
    target_compile_definitions(test_v4l2_gpio PRIVATE ALIGND_HAVE_GPIO_DRIVER=1)
  endif()
endif()

# Which software-trigger firing a frame answers (pure logic, no camera), and
# the group that fires a rig's cameras (its threads, also under TSan).
if(TARGET alignd_driver_aravis)
  alignd_add_gtest(test_trigger_matcher
    SOURCES trigger_matcher_test.cpp
    LIBS alignd::driver_aravis
    LABELS "unit")
  alignd_add_gtest(test_software_trigger_group
    SOURCES software_trigger_group_test.cpp
    LIBS alignd::driver_aravis
    LABELS "unit;threads")
endif()
