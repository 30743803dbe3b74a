# Test suite. Labels:
#   unit         fast, no external processes
#   integration  real processes, sockets, files (alignd replay, fake cameras)
#   threads      touches threads: also run in the ThreadSanitizer build
#   soak         long-running (short form in the test command)
# Benchmarks live in tests/bench and are never registered with ctest.
find_package(GTest REQUIRED)
include(GoogleTest)

# alignd_add_gtest(<name> SOURCES ... LIBS ... LABELS ... [TIMEOUT s]
#                  [RESOURCE_LOCK name] [COST s])
# RESOURCE_LOCK: the test cases never run at the same time as any other test
# holding the same lock (ctest -j), e.g. those that cpack one build directory.
# COST: about how long each test case runs (s); ctest -j starts the costliest
# first, so that a long one does not begin last and hold the run up (a fresh
# clone has no CTestCostData.txt to order by).
# `alignd_threads_tests` builds just the tests labelled `threads` (and what
# they run): the ThreadSanitizer stage of tools/test builds only that.
# `alignd_sanitizer_tests` builds the tests the AddressSanitizer stage runs
# (labels unit or integration, none of vm, soak, compare, package) and what
# they run: not the method comparison's tools, nor the package's.
add_custom_target(alignd_threads_tests)
add_custom_target(alignd_sanitizer_tests)

function(alignd_add_gtest name)
  cmake_parse_arguments(ARG "" "TIMEOUT;RESOURCE_LOCK;COST" "SOURCES;LIBS;LABELS" ${ARGN})
  add_executable(${name} ${ARG_SOURCES})
  # The tree's directories come from alignd_test_paths (tests/support/paths.h),
  # not from definitions here: the test's objects do not depend on the path.
  target_link_libraries(${name} PRIVATE ${ARG_LIBS} alignd_test_paths GTest::gtest
                        GTest::gtest_main)
  alignd_set_warnings(${name})
  # The test's own code is compiled at a lower level than the code under test
  # (in the libraries it links, which keep the build's): test code is two
  # thirds of the build's compile time. One test file here: 23 s at -O3, 12 s
  # at -O1; in the ASan build 14 s at -O1, 8 s at -O0.
  target_compile_options(${name} PRIVATE $<$<CONFIG:Release>:-O1>)
  if(ALIGND_SANITIZE STREQUAL "address")
    target_compile_options(${name} PRIVATE -O0)
  endif()
  if(NOT ARG_TIMEOUT)
    set(ARG_TIMEOUT 300)
  endif()
  gtest_discover_tests(${name} PROPERTIES TIMEOUT ${ARG_TIMEOUT} TEST_LIST ${name}_TESTS
                       DISCOVERY_TIMEOUT 60)
  # gtest_discover_tests cannot pass a list-valued property (every label but
  # the first is lost), so the labels are set by a script ctest runs after the
  # discovered tests are defined.
  set(label_script "${CMAKE_CURRENT_BINARY_DIR}/${name}_labels.cmake")
  set(extra_properties "")
  if(ARG_RESOURCE_LOCK)
    string(APPEND extra_properties " RESOURCE_LOCK ${ARG_RESOURCE_LOCK}")
  endif()
  if(ARG_COST)
    string(APPEND extra_properties " COST ${ARG_COST}")
  endif()
  file(WRITE "${label_script}"
       "foreach(t IN LISTS ${name}_TESTS)\n"
       "  set_tests_properties(\"\${t}\" PROPERTIES LABELS \"${ARG_LABELS}\"${extra_properties})\n"
       "endforeach()\n")
  set_property(DIRECTORY APPEND PROPERTY TEST_INCLUDE_FILES "${label_script}")
  if("threads" IN_LIST ARG_LABELS)
    add_dependencies(alignd_threads_tests ${name})
  endif()
  if(("unit" IN_LIST ARG_LABELS OR "integration" IN_LIST ARG_LABELS) AND NOT "vm" IN_LIST ARG_LABELS
     AND NOT "soak" IN_LIST ARG_LABELS AND NOT "compare" IN_LIST ARG_LABELS
     AND NOT "package" IN_LIST ARG_LABELS)
    add_dependencies(alignd_sanitizer_tests ${name})
  endif()
endfunction()

add_subdirectory(support)
add_subdirectory(unit)
add_subdirectory(integration)
if(ALIGND_BUILD_BENCHMARKS)
  add_subdirectory(bench)
endif()
# libFuzzer targets need clang++ (built as a project of their own by tools/fuzz).
find_program(ALIGND_CLANGXX clang++)
if(ALIGND_CLANGXX)
  set(fuzz_default ON)
else()
  set(fuzz_default OFF)
endif()
option(ALIGND_BUILD_FUZZERS "register the bounded fuzz runs (label fuzz)" ${fuzz_default})
if(ALIGND_BUILD_FUZZERS)
  add_subdirectory(fuzz)
endif()
