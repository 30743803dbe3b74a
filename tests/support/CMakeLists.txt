# Helpers shared by the integration tests: child processes, temporary
# directories, cached synthetic flights from the real simulator.
add_library(alignd_test_support STATIC process.cpp)
add_library(alignd::test_support ALIAS alignd_test_support)
target_include_directories(alignd_test_support PUBLIC ${PROJECT_SOURCE_DIR})
target_compile_definitions(alignd_test_support PRIVATE ALIGND_BINARY_DIR="${PROJECT_BINARY_DIR}")
alignd_set_warnings(alignd_test_support)
