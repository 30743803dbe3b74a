# Replay of recorded flights: video files (OpenCV's FFmpeg backend) and image
# sequences (OpenCV imgcodecs), paced like a live camera or as fast as possible.
add_library(alignd_driver_replay STATIC replay_source.cpp)
add_library(alignd::driver_replay ALIAS alignd_driver_replay)
target_link_libraries(alignd_driver_replay PUBLIC alignd::core opencv_core
                      PRIVATE opencv_imgproc opencv_imgcodecs opencv_videoio)
alignd_set_warnings(alignd_driver_replay)
