# alignd-calibrate: stereo calibration from chessboard or ChArUco pairs,
# written in the calibration format of daemon/align (calibration I/O only;
# nothing else of the daemon).
# ChArUco boards: OpenCV's contrib aruco module (Debian's libopencv-contrib-dev,
# a dependency of libopencv-dev).
find_package(OpenCV 4 REQUIRED COMPONENTS aruco)
add_executable(alignd-calibrate calibrate_main.cpp)
target_link_libraries(alignd-calibrate PRIVATE alignd::align opencv_aruco opencv_calib3d
                      opencv_imgproc opencv_imgcodecs CLI11::CLI11)
alignd_set_warnings(alignd-calibrate)
install(TARGETS alignd-calibrate RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
