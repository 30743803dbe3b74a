# The synthetic flight simulator: the reference rig, a procedural ground with
# trees, an exact ray caster and the ground truth it writes. Depends on
# alignment (calibration I/O, RigAligner for the true disparity) and OpenCV;
# knows nothing of cameras, storage or the pipeline.
add_library(alignd_sim STATIC
  flight_plan.cpp
  ground_scene.cpp
  ground_truth.cpp
  ray_caster.cpp
  reference_rig.cpp)
add_library(alignd::sim ALIAS alignd_sim)
target_link_libraries(alignd_sim PUBLIC alignd::align opencv_core opencv_imgproc opencv_calib3d)
alignd_set_warnings(alignd_sim)

# The ChArUco target is drawn by OpenCV's contrib aruco module (Debian's
# libopencv-contrib-dev, a dependency of libopencv-dev).
find_package(OpenCV 4 REQUIRED COMPONENTS aruco)
add_executable(alignd-simulate simulate_main.cpp)
target_link_libraries(alignd-simulate PRIVATE alignd::sim opencv_aruco opencv_imgcodecs
                      CLI11::CLI11)
alignd_set_warnings(alignd-simulate)
install(TARGETS alignd-simulate RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
