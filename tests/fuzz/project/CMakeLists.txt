# The libFuzzer targets, a project of their own built with clang++ (the main
# build may use g++, and libFuzzer needs clang): tools/fuzz configures it under
# <build>/fuzz and runs each target on its corpus in tests/fuzz/corpus/<target>/.
# The code under test is compiled here with coverage instrumentation and
# ASan+UBSan; the libraries it uses (yaml-cpp, OpenCV, libtiff) are not.
cmake_minimum_required(VERSION 3.25)
project(alignd_fuzz CXX)
if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
  message(FATAL_ERROR "the fuzzers need clang++ (libFuzzer): -DCMAKE_CXX_COMPILER=clang++")
endif()
set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
get_filename_component(ALIGND_ROOT "${CMAKE_CURRENT_SOURCE_DIR}/../../.." ABSOLUTE)

find_package(OpenCV REQUIRED COMPONENTS core imgproc calib3d)
find_package(yaml-cpp REQUIRED)
find_package(nlohmann_json REQUIRED)
find_package(PNG REQUIRED)
find_package(ZLIB REQUIRED)
find_package(spdlog REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(SYSTEMD REQUIRED IMPORTED_TARGET libsystemd)
pkg_check_modules(ZSTD REQUIRED IMPORTED_TARGET libzstd)
pkg_check_modules(LIBDEFLATE REQUIRED IMPORTED_TARGET libdeflate)

# -O1 and line tables only (what ASan's and libFuzzer's stack traces print):
# the build is part of the test suite, so it compiles no more than the
# fuzzers run, as fast as the instrumentation allows. NDEBUG as in the
# release build (RelWithDebInfo's -O2 -g left out).
set(CMAKE_CXX_FLAGS_RELWITHDEBINFO "-DNDEBUG")
set(FUZZ_FLAGS -fsanitize=fuzzer-no-link,address,undefined -fno-sanitize-recover=undefined
    -fno-omit-frame-pointer -gline-tables-only -O1)
set(FUZZ_LINK -fsanitize=fuzzer,address,undefined)
find_package(Threads REQUIRED)

# What the config parser calls in daemon/core: the YAML reader, the CPU list
# and thread role names (realtime), the disparity source names (frame_set).
# A link error names what is missing when the parser calls more.
add_library(fuzz_core STATIC ${ALIGND_ROOT}/daemon/core/yaml_reader.cpp
                             ${ALIGND_ROOT}/daemon/core/realtime.cpp
                             ${ALIGND_ROOT}/daemon/core/frame_set.cpp)
target_include_directories(fuzz_core PUBLIC ${ALIGND_ROOT})
target_compile_options(fuzz_core PRIVATE ${FUZZ_FLAGS})
target_link_libraries(fuzz_core PUBLIC yaml-cpp opencv_core Threads::Threads)

# The storage code the config parser reaches only for its format, codec and
# fsync names (parseImageFormat, parseTiffCodec, parseFsyncPolicy), with the
# PNG and TIFF encoders and the TIFF tags it links: instrumented too, at -O0 (the writer itself is not
# fuzzed, and at -O1 it is the longest file to build).
add_library(fuzz_storage STATIC ${ALIGND_ROOT}/daemon/storage/index_columns.cpp
                                ${ALIGND_ROOT}/daemon/storage/session_writer.cpp
                                ${ALIGND_ROOT}/daemon/storage/png_encoder.cpp
                                ${ALIGND_ROOT}/daemon/storage/tiff_encoder.cpp
                                ${ALIGND_ROOT}/daemon/storage/frame_metadata.cpp)
target_include_directories(fuzz_storage PUBLIC ${ALIGND_ROOT})
target_compile_options(fuzz_storage PRIVATE ${FUZZ_FLAGS} -O0)
target_link_libraries(fuzz_storage PUBLIC opencv_core opencv_imgproc PNG::PNG ZLIB::ZLIB
                                          PkgConfig::ZSTD PkgConfig::LIBDEFLATE spdlog::spdlog fuzz_core)

function(alignd_fuzzer name)
  cmake_parse_arguments(ARG "" "" "SOURCES;LIBS" ${ARGN})
  add_executable(${name} ${ARG_SOURCES})
  target_include_directories(${name} PRIVATE ${ALIGND_ROOT})
  target_compile_options(${name} PRIVATE ${FUZZ_FLAGS} -Wall -Wextra)
  target_link_options(${name} PRIVATE ${FUZZ_LINK})
  target_link_libraries(${name} PRIVATE ${ARG_LIBS})
endfunction()

alignd_fuzzer(config_fuzzer
  SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/../config_fuzzer.cpp
          ${ALIGND_ROOT}/daemon/app/daemon_config.cpp
  LIBS fuzz_storage fuzz_core yaml-cpp)

alignd_fuzzer(calibration_fuzzer
  SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/../calibration_fuzzer.cpp
          ${ALIGND_ROOT}/daemon/align/calibration.cpp
  LIBS opencv_core opencv_imgproc opencv_calib3d)

alignd_fuzzer(request_fuzzer
  SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/../request_fuzzer.cpp
          ${ALIGND_ROOT}/daemon/health/health_server.cpp
  LIBS nlohmann_json::nlohmann_json spdlog::spdlog Threads::Threads)

alignd_fuzzer(mavlink_fuzzer
  SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/../mavlink_fuzzer.cpp
          ${ALIGND_ROOT}/drivers/mavlink/mavlink_parser.cpp
          ${ALIGND_ROOT}/daemon/telemetry/boot_clock.cpp
          ${ALIGND_ROOT}/daemon/telemetry/pose_history.cpp)
