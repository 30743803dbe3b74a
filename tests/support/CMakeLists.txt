# Helpers shared by the integration tests: child processes, temporary
# directories, cached synthetic flights from the real simulator.
# alignd_test_paths: the tree's source and build directories (paths.h), the
# one object that names them; every test links it.
add_library(alignd_test_paths STATIC paths.cpp)
target_include_directories(alignd_test_paths PUBLIC ${PROJECT_SOURCE_DIR})
target_compile_definitions(alignd_test_paths PRIVATE
  ALIGND_TEST_SOURCE_DIR="${PROJECT_SOURCE_DIR}" ALIGND_TEST_BINARY_DIR="${PROJECT_BINARY_DIR}")
alignd_set_warnings(alignd_test_paths)

add_library(alignd_test_support STATIC process.cpp)
add_library(alignd::test_support ALIAS alignd_test_support)
target_include_directories(alignd_test_support PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(alignd_test_support PUBLIC alignd_test_paths)
alignd_set_warnings(alignd_test_support)
