# Camera sources behind one interface, one folder per source. The interface
# is the pipeline's (daemon/pipeline/frame_source.h, alignd::source_api):
# drivers depend on it and on the frame types of daemon/core only, and know
# nothing of alignment or storage.
add_subdirectory(replay)
add_subdirectory(aravis)
add_subdirectory(v4l2)
add_subdirectory(gpio)
add_subdirectory(mavlink)

# The registry of sources by name, with every driver this build has.
add_library(alignd_drivers STATIC source_registry.cpp replay/replay_config.cpp)
add_library(alignd::drivers ALIAS alignd_drivers)
target_link_libraries(alignd_drivers PUBLIC alignd::core alignd::yaml alignd::driver_replay)
# Live drivers register here once their config sections are wired (aravis, v4l2).
alignd_set_warnings(alignd_drivers)
if(TARGET alignd_driver_aravis)
  target_sources(alignd_drivers PRIVATE aravis/aravis_config.cpp)
  target_compile_definitions(alignd_drivers PRIVATE ALIGND_HAVE_ARAVIS)
  target_link_libraries(alignd_drivers PUBLIC alignd::driver_aravis)
endif()
if(TARGET alignd_driver_v4l2)
  target_sources(alignd_drivers PRIVATE v4l2/v4l2_config.cpp)
  target_compile_definitions(alignd_drivers PRIVATE ALIGND_HAVE_V4L2)
  target_link_libraries(alignd_drivers PUBLIC alignd::driver_v4l2)
endif()
