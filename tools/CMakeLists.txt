# Tools: the synthetic flight simulator, the evaluation against ground truth,
# alignctl, the calibration tool, the method comparison.
add_subdirectory(simulate)
add_subdirectory(eval)
add_subdirectory(alignctl)
add_subdirectory(calibrate)
add_subdirectory(compare)
