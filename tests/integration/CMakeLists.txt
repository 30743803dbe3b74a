add_subdirectory(replay)
add_subdirectory(aravis)
add_subdirectory(health)
add_subdirectory(vm)
