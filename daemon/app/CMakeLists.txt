# The alignd executable: command line, config, wiring of sources, pipeline,
# health and storage.
if(ALIGND_SANITIZE)
  set(ALIGND_SANITIZE_SUFFIX "+${ALIGND_SANITIZE}-sanitizer")
endif()
configure_file(version.h.in ${CMAKE_CURRENT_BINARY_DIR}/generated/daemon/app/version.h @ONLY)

add_library(alignd_app STATIC daemon_config.cpp run.cpp health_bridge.cpp)
add_library(alignd::app ALIAS alignd_app)
target_include_directories(alignd_app PUBLIC ${CMAKE_CURRENT_BINARY_DIR}/generated)
target_link_libraries(alignd_app PUBLIC alignd::pipeline alignd::drivers alignd::yaml alignd::health spdlog::spdlog)
alignd_set_warnings(alignd_app)

add_executable(alignd main.cpp)
target_link_libraries(alignd PRIVATE alignd::app CLI11::CLI11)
alignd_set_warnings(alignd)
install(TARGETS alignd RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
