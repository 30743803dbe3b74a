# Bounded libFuzzer runs as ctest tests (label `fuzz`). The fuzzers are their
# own small CMake project (tests/fuzz/project) built with clang++ by tools/fuzz,
# whatever compiler builds the rest: the test `fuzz_build` configures and
# builds it under <build>/fuzz, then one test per target runs it for
# ALIGND_FUZZ_SECONDS on its corpus in tests/fuzz/corpus/<target>/. An input
# that hangs fails it (--strict-timeouts), but for OpenCV's known hang.
set(ALIGND_FUZZ_SECONDS 20 CACHE STRING "seconds per fuzzer in the ctest run")
set(fuzz_script "${PROJECT_SOURCE_DIR}/tools/fuzz")
set(fuzz_dir "${PROJECT_BINARY_DIR}/fuzz")
add_test(NAME fuzz_build COMMAND "${fuzz_script}" --build-dir "${fuzz_dir}" --build-only)
# COST: started first by ctest -j, as its fuzz runs wait for it.
set_tests_properties(fuzz_build PROPERTIES LABELS "fuzz" FIXTURES_SETUP fuzzers TIMEOUT 900
                     COST 90)
foreach(target config calibration request mavlink)
  add_test(NAME fuzz_${target}
           COMMAND "${fuzz_script}" --build-dir "${fuzz_dir}" --no-build --strict-timeouts
                   --time ${ALIGND_FUZZ_SECONDS} ${target})
  math(EXPR fuzz_timeout "${ALIGND_FUZZ_SECONDS} * 3 + 60")
  set_tests_properties(fuzz_${target} PROPERTIES LABELS "fuzz" FIXTURES_REQUIRED fuzzers
                       TIMEOUT ${fuzz_timeout})
endforeach()
