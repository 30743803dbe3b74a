# Camera sources behind one interface (frame_source.h), one folder per source.
# Drivers depend on the frame types of daemon/core only: they know nothing of
# alignment or storage.
add_subdirectory(replay)
add_subdirectory(aravis)
add_subdirectory(v4l2)
add_subdirectory(gpio)
