cmake_minimum_required(VERSION 3.25)
project(alignd VERSION 0.1.0 LANGUAGES C CXX
        DESCRIPTION "On-board image alignment daemon for multi-aperture camera payloads")

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(ALIGND_WERROR "Treat warnings as errors on alignd's own targets" ON)
set(ALIGND_SANITIZE "" CACHE STRING "Sanitizer build: empty, 'address' (ASan+UBSan) or 'thread' (TSan)")
option(ALIGND_BUILD_TESTS "Build the test suite" ON)
option(ALIGND_BUILD_BENCHMARKS "Build the Google Benchmark programs" ON)
option(ALIGND_WITH_ARAVIS "Build the Aravis (GigE Vision / USB3 Vision) driver when libaravis is present" ON)
option(ALIGND_WITH_V4L2 "Build the V4L2 driver when the kernel headers are present" ON)
option(ALIGND_WITH_GPIOD "Build the libgpiod trigger when libgpiod is present" ON)

list(APPEND CMAKE_MODULE_PATH ${CMAKE_CURRENT_SOURCE_DIR}/cmake)
include(AligndWarnings)
# The unit and the Debian package (cmake/Packaging.cmake) assume /usr.
if(CMAKE_INSTALL_PREFIX_INITIALIZED_TO_DEFAULT)
  set(CMAKE_INSTALL_PREFIX /usr CACHE PATH "Install prefix" FORCE)
endif()
include(GNUInstallDirs)

# Sanitizers apply to everything the project compiles (not to Debian's libraries).
if(ALIGND_SANITIZE STREQUAL "address")
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
elseif(ALIGND_SANITIZE STREQUAL "thread")
  # GCC 12 warns (-Wtsan) wherever a header uses std::atomic_thread_fence,
  # which ThreadSanitizer does not model: readerwriterqueue's SPSC queue does.
  # The queue's fences pair with its own atomics; TSan then sees those
  # atomics' acquire/release, and our code uses no fence of its own.
  add_compile_options(-fsanitize=thread -fno-omit-frame-pointer -Wno-tsan)
  add_link_options(-fsanitize=thread)
elseif(NOT ALIGND_SANITIZE STREQUAL "")
  message(FATAL_ERROR "ALIGND_SANITIZE must be empty, 'address' or 'thread', not '${ALIGND_SANITIZE}'")
endif()

find_package(Threads REQUIRED)
find_package(OpenCV 4 REQUIRED COMPONENTS core imgproc imgcodecs videoio calib3d features2d video)
find_package(spdlog REQUIRED)
find_package(yaml-cpp REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_package(CLI11 REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(SYSTEMD REQUIRED IMPORTED_TARGET libsystemd)
find_path(READERWRITERQUEUE_INCLUDE_DIR readerwriterqueue/readerwriterqueue.h REQUIRED)
add_library(alignd_readerwriterqueue INTERFACE)
target_include_directories(alignd_readerwriterqueue SYSTEM INTERFACE ${READERWRITERQUEUE_INCLUDE_DIR})
add_library(moodycamel::readerwriterqueue ALIAS alignd_readerwriterqueue)

if(ALIGND_WITH_ARAVIS)
  pkg_check_modules(ARAVIS IMPORTED_TARGET aravis-0.8)
endif()
if(ALIGND_WITH_GPIOD)
  pkg_check_modules(GPIOD IMPORTED_TARGET libgpiod)
endif()

# Version and provenance, baked into the binaries.
execute_process(COMMAND git rev-parse --short=12 HEAD WORKING_DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR}
                OUTPUT_VARIABLE ALIGND_GIT_REVISION OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET)
if(NOT ALIGND_GIT_REVISION)
  set(ALIGND_GIT_REVISION "unknown")
endif()

add_subdirectory(daemon)
add_subdirectory(drivers)
add_subdirectory(tools)
add_subdirectory(systemd)
include(Packaging)

if(ALIGND_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
