# The alignd executable and the libraries it is built from. Dependency rules:
#   core     -> OpenCV core only (frames, pool, queues)
#   align    -> core, OpenCV (calibration, maps); knows nothing of cameras
#   storage  -> core, libdeflate, libzstd, libpng (session files, index; no OpenCV imgcodecs)
#   faults   -> storage (fault-injection decorators for the tests)
#   pipeline -> core, align, storage, faults (the stages and their threads); it holds
#               the camera interface the drivers implement (frame_source.h)
#               and names no driver
#   app      -> everything (config, command line, main): the only place that
#               names concrete drivers

add_library(alignd_core STATIC
  core/frame.cpp
  core/frame_pool.cpp
  core/frame_set.cpp
  core/realtime.cpp
  core/spsc_queue.cpp
  core/wakeup.cpp)
add_library(alignd::core ALIAS alignd_core)
target_include_directories(alignd_core PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(alignd_core PUBLIC opencv_core moodycamel::readerwriterqueue Threads::Threads)
alignd_set_warnings(alignd_core)

# Checked YAML reading for the daemon config and the drivers' sections.
add_library(alignd_yaml STATIC core/yaml_reader.cpp)
add_library(alignd::yaml ALIAS alignd_yaml)
target_include_directories(alignd_yaml PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(alignd_yaml PUBLIC yaml-cpp)
alignd_set_warnings(alignd_yaml)
alignd_not_per_pixel(alignd_yaml)

add_subdirectory(remap)
add_subdirectory(align)
add_subdirectory(storage)
add_subdirectory(faults)
add_subdirectory(health)
add_subdirectory(telemetry)
add_subdirectory(pipeline)
add_subdirectory(app)
