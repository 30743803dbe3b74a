# Health: the Unix-socket health and control server, sd_notify, the watchdog
# policy. Depends on core only; the pipeline implements HealthProvider.
add_library(alignd_health STATIC
  health_server.cpp
  process_cost.cpp
  service_log.cpp
  systemd_notifier.cpp)
add_library(alignd::health ALIAS alignd_health)
target_link_libraries(alignd_health
  PUBLIC alignd::core nlohmann_json::nlohmann_json
  PRIVATE PkgConfig::SYSTEMD spdlog::spdlog)
alignd_set_warnings(alignd_health)
alignd_not_per_pixel(alignd_health)
