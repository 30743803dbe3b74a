# The method comparison end to end on a small benchmark dataset: the real
# tools/method-comparison script, alignd-simulate, alignd-compare, alignd
# replay and alignd-eval. Judges the end-point-error claims only (no timing).
alignd_add_gtest(test_method_comparison
  SOURCES method_comparison_test.cpp
  LIBS alignd::test_support
  # `compare`: left out of the ASan stage for its length (the tools it runs are
  # exercised under ASan by the replay tests).
  LABELS "integration;compare"
  TIMEOUT 1200
  COST 140)
target_compile_definitions(test_method_comparison
  PRIVATE ALIGND_METHOD_COMPARISON="${PROJECT_SOURCE_DIR}/tools/method-comparison")
add_dependencies(test_method_comparison alignd alignd-simulate alignd-compare alignd-eval)
