# alignctl: the health and control client (talks the protocol of
# daemon/health/README.md; links nothing of the daemon).
add_library(alignd_ctl STATIC
  control_client.cpp
  status_view.cpp)
add_library(alignd::ctl ALIAS alignd_ctl)
target_include_directories(alignd_ctl PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(alignd_ctl PUBLIC nlohmann_json::nlohmann_json)
alignd_set_warnings(alignd_ctl)
alignd_not_per_pixel(alignd_ctl)

add_executable(alignctl main.cpp)
target_link_libraries(alignctl PRIVATE alignd::ctl CLI11::CLI11)
alignd_set_warnings(alignctl)
alignd_not_per_pixel(alignctl)
install(TARGETS alignctl RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
