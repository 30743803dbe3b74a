# GPIO trigger: the trigger log (no dependencies, used by every camera source
# that labels frames with trigger ids) and the libgpiod driver.
add_library(alignd_trigger_log STATIC trigger_log.cpp)
add_library(alignd::trigger_log ALIAS alignd_trigger_log)
target_include_directories(alignd_trigger_log PUBLIC ${PROJECT_SOURCE_DIR})
alignd_set_warnings(alignd_trigger_log)

if(TARGET PkgConfig::GPIOD)
  # gpio_config.cpp: the `trigger:` config section.
  add_library(alignd_driver_gpio STATIC gpio_trigger.cpp gpio_config.cpp)
  add_library(alignd::driver_gpio ALIAS alignd_driver_gpio)
  target_link_libraries(alignd_driver_gpio
                        PUBLIC alignd::source_api alignd::core alignd::trigger_log alignd::yaml
                        PRIVATE PkgConfig::GPIOD Threads::Threads)
  alignd_set_warnings(alignd_driver_gpio)
endif()
