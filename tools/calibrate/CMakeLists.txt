# alignd-calibrate: stereo calibration from chessboard pairs, written in the
# calibration format of daemon/align (calibration I/O only; nothing else of
# the daemon).
add_executable(alignd-calibrate calibrate_main.cpp)
target_link_libraries(alignd-calibrate PRIVATE alignd::align opencv_calib3d opencv_imgproc
                      opencv_imgcodecs CLI11::CLI11)
alignd_set_warnings(alignd-calibrate)
install(TARGETS alignd-calibrate RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
