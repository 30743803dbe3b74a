# Evaluation against ground truth: geometric end-point error of fused maps on
# a ground plane, SSIM over the valid overlap, and whole alignd sessions of a
# synthetic flight. Depends on alignment, storage (readIndex) and the
# simulator's geometry; knows nothing of cameras or the pipeline.
add_library(alignd_eval STATIC
  ground_epe.cpp
  session_eval.cpp
  ssim.cpp)
add_library(alignd::eval ALIAS alignd_eval)
target_link_libraries(alignd_eval PUBLIC alignd::align alignd::sim alignd::storage opencv_core
                      opencv_imgproc opencv_imgcodecs PRIVATE nlohmann_json::nlohmann_json)
alignd_set_warnings(alignd_eval)

add_executable(alignd-eval eval_main.cpp)
target_link_libraries(alignd-eval PRIVATE alignd::eval CLI11::CLI11)
alignd_set_warnings(alignd-eval)
install(TARGETS alignd-eval RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
