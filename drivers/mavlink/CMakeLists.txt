# MAVLink telemetry: the frame parser (no dependencies), the UDP/serial
# transport on its own thread, and the .tlog reader.
add_library(alignd_driver_mavlink STATIC mavlink_parser.cpp mavlink_transport.cpp tlog_reader.cpp)
add_library(alignd::driver_mavlink ALIAS alignd_driver_mavlink)
target_include_directories(alignd_driver_mavlink PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(alignd_driver_mavlink PUBLIC Threads::Threads)
alignd_set_warnings(alignd_driver_mavlink)
