# GigE Vision / USB3 Vision cameras through Aravis 0.8, and the software
# trigger that fires a rig's cameras together. Built only when libaravis is
# found (the top-level CMakeLists looks for it).
if(TARGET PkgConfig::ARAVIS)
  add_library(alignd_driver_aravis STATIC aravis_source.cpp software_trigger_group.cpp
    trigger_matcher.cpp)
  add_library(alignd::driver_aravis ALIAS alignd_driver_aravis)
  target_link_libraries(alignd_driver_aravis
    PUBLIC alignd::source_api alignd::core opencv_core Threads::Threads
    PRIVATE PkgConfig::ARAVIS spdlog::spdlog)
  alignd_set_warnings(alignd_driver_aravis)
endif()
