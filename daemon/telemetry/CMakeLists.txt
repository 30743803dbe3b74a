# The pose history: telemetry samples on the host clock, read by the frame path;
# the height above the ground from it; the telemetry section of the health status.
add_library(alignd_telemetry STATIC boot_clock.cpp pose_history.cpp telemetry_status.cpp
            ground_height.cpp set_pose_lookup.cpp)
add_library(alignd::telemetry ALIAS alignd_telemetry)
target_include_directories(alignd_telemetry PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(alignd_telemetry PUBLIC alignd::core alignd::driver_mavlink nlohmann_json::nlohmann_json)
alignd_set_warnings(alignd_telemetry)
