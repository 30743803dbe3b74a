# The pipeline stages and their threads: capture hand-off, pairing, align, write.

# The camera interface (frame_source.h: FrameSource, FrameSink) that the
# drivers implement and the pipeline consumes; header only, frame types only.
add_library(alignd_source_api INTERFACE)
add_library(alignd::source_api ALIAS alignd_source_api)
target_link_libraries(alignd_source_api INTERFACE alignd::core)

# Pairing and the latency window depend on the frame types only.
add_library(alignd_pairing STATIC
  frame_pairer.cpp
  latency_window.cpp)
add_library(alignd::pairing ALIAS alignd_pairing)
target_link_libraries(alignd_pairing PUBLIC alignd::core)
alignd_set_warnings(alignd_pairing)

# The disparity planner: every set's plan (maps, disparity, its source), the
# trackers that feed it and the map builder thread. Knows nothing of cameras
# or storage.
add_library(alignd_planner STATIC planner/disparity_planner.cpp)
add_library(alignd::planner ALIAS alignd_planner)
target_link_libraries(alignd_planner PUBLIC alignd::pairing alignd::align alignd::tracking spdlog::spdlog)
alignd_set_warnings(alignd_planner)

add_library(alignd_pipeline STATIC capture_sink.cpp pipeline.cpp set_quality.cpp)
add_library(alignd::pipeline ALIAS alignd_pipeline)
target_link_libraries(alignd_pipeline PUBLIC alignd::source_api alignd::pairing alignd::planner alignd::align alignd::tracking alignd::storage alignd::faults spdlog::spdlog)
alignd_set_warnings(alignd_pipeline)
