# Replay of recorded flights: video files (OpenCV's FFmpeg backend) and image
# sequences, paced like a live camera or as fast as possible.
#
# Binary PGM is read here by hand. Everything that needs OpenCV's imgcodecs or
# videoio (video files, PNG, TIFF, PPM, ...) lives in the decode module
# alignd-replay-decode.so (replay_decode_abi.h), which the replay source
# dlopen()s on first need: the daemon itself links neither library, so a daemon
# running cameras or replaying PGM never maps them (with them: about 240
# libraries, +55 MB RSS).
add_library(alignd_replay_decode MODULE replay_decode_module.cpp)
set_target_properties(alignd_replay_decode PROPERTIES
  OUTPUT_NAME alignd-replay-decode PREFIX ""
  CXX_VISIBILITY_PRESET hidden VISIBILITY_INLINES_HIDDEN ON)
target_include_directories(alignd_replay_decode PRIVATE ${PROJECT_SOURCE_DIR})
target_link_libraries(alignd_replay_decode PRIVATE opencv_core opencv_imgcodecs opencv_videoio)
alignd_set_warnings(alignd_replay_decode)
install(TARGETS alignd_replay_decode LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR}/alignd)

add_library(alignd_driver_replay STATIC pgm_reader.cpp replay_decoder.cpp replay_source.cpp)
add_library(alignd::driver_replay ALIAS alignd_driver_replay)
target_link_libraries(alignd_driver_replay PUBLIC alignd::source_api alignd::core opencv_core
                      PRIVATE opencv_imgproc ${CMAKE_DL_LIBS})
alignd_set_warnings(alignd_driver_replay)
# Where replay_decoder.cpp looks for the module: beside the build when the
# program runs from the build tree, else at the install path relative to the
# program's directory.
file(RELATIVE_PATH _replay_decoder_rel ${CMAKE_INSTALL_FULL_BINDIR}
     ${CMAKE_INSTALL_FULL_LIBDIR}/alignd/alignd-replay-decode.so)
set_property(SOURCE replay_decoder.cpp APPEND PROPERTY COMPILE_DEFINITIONS
  ALIGND_REPLAY_BUILD_TREE="${PROJECT_BINARY_DIR}"
  ALIGND_REPLAY_DECODER_BUILD_PATH="$<TARGET_FILE:alignd_replay_decode>"
  ALIGND_REPLAY_DECODER_INSTALL_REL="${_replay_decoder_rel}")
# Whatever links the replay source gets the module built too.
add_dependencies(alignd_driver_replay alignd_replay_decode)
