# alignd-compare: the method comparison on simulated flights (alignd's fused
# maps and tracker against the published method, Lucas-Kanade and ECC).
add_executable(alignd-compare compare_main.cpp)
target_link_libraries(alignd-compare PRIVATE alignd::tracking alignd::sim opencv_video
                      opencv_imgcodecs CLI11::CLI11)
alignd_set_warnings(alignd-compare)
install(TARGETS alignd-compare RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
