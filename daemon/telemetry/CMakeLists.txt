#The pose history : telemetry samples on the host clock, read by the frame path.
add_library(alignd_telemetry STATIC boot_clock.cpp pose_history.cpp)
    add_library(alignd::telemetry ALIAS alignd_telemetry)
        target_include_directories(alignd_telemetry PUBLIC ${PROJECT_SOURCE_DIR})
            target_link_libraries(alignd_telemetry PUBLIC alignd::driver_mavlink)
                alignd_set_warnings(alignd_telemetry)
