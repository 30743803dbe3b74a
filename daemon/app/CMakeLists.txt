# The alignd executable: command line, config, wiring of sources, pipeline,
# health and storage.
if(ALIGND_SANITIZE)
  set(ALIGND_SANITIZE_SUFFIX "+${ALIGND_SANITIZE}-sanitizer")
endif()
configure_file(version.h.in ${CMAKE_CURRENT_BINARY_DIR}/generated/daemon/app/version.h @ONLY)

add_library(alignd_app STATIC daemon_config.cpp run.cpp health_bridge.cpp provenance.cpp
  session_replay.cpp)
add_library(alignd::app ALIAS alignd_app)
target_include_directories(alignd_app PUBLIC ${CMAKE_CURRENT_BINARY_DIR}/generated)
target_link_libraries(alignd_app PUBLIC alignd::pipeline alignd::drivers alignd::yaml alignd::health spdlog::spdlog)
alignd_set_warnings(alignd_app)
alignd_not_per_pixel(alignd_app)
# provenance.cpp reports the run-time Aravis and libgpiod versions.
if(TARGET PkgConfig::ARAVIS)
  target_link_libraries(alignd_app PRIVATE PkgConfig::ARAVIS)
  set_property(SOURCE provenance.cpp APPEND PROPERTY COMPILE_DEFINITIONS ALIGND_HAVE_ARAVIS)
endif()
if(TARGET PkgConfig::GPIOD)
  target_link_libraries(alignd_app PRIVATE PkgConfig::GPIOD)
  set_property(SOURCE provenance.cpp APPEND PROPERTY COMPILE_DEFINITIONS ALIGND_HAVE_GPIOD)
endif()
if(TARGET PkgConfig::GPIOD)
  # The config's `trigger:` section (main.cpp); drivers/gpio builds alignd_driver_gpio then.
  target_link_libraries(alignd_app PUBLIC alignd::driver_gpio)
  target_compile_definitions(alignd_app PUBLIC ALIGND_HAVE_GPIO)
endif()

add_executable(alignd main.cpp)
target_link_libraries(alignd PRIVATE alignd::app CLI11::CLI11)
alignd_set_warnings(alignd)
alignd_not_per_pixel(alignd)
install(TARGETS alignd RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
