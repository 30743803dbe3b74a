# MAVLink telemetry: the frame parser (no dependencies).
add_library(alignd_driver_mavlink STATIC mavlink_parser.cpp)
add_library(alignd::driver_mavlink ALIAS alignd_driver_mavlink)
target_include_directories(alignd_driver_mavlink PUBLIC ${PROJECT_SOURCE_DIR})
alignd_set_warnings(alignd_driver_mavlink)
