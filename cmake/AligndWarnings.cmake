# alignd_set_warnings(<target>): the warning set of alignd's own targets.
function(alignd_set_warnings target)
  target_compile_options(${target} PRIVATE -Wall -Wextra -Wshadow -Wnon-virtual-dtor -Wpedantic)
  if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU" AND CMAKE_CXX_COMPILER_VERSION VERSION_LESS 13)
    # GCC 12 reports -Wrestrict inside libstdc++'s own std::string operator+
    # at -O2 (GCC bug 105651, fixed in 13): a false positive, not our code.
    target_compile_options(${target} PRIVATE -Wno-restrict)
  endif()
  if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU" AND CMAKE_CXX_COMPILER_VERSION VERSION_LESS 13
     AND NOT ALIGND_SANITIZE STREQUAL "")
    # Under -fsanitize at -O1, GCC 12 reports -Wmaybe-uninitialized inside
    # libstdc++'s <regex> (std::function members of its NFA states): the
    # sanitizer instrumentation defeats the analysis. The release build keeps
    # the warning.
    target_compile_options(${target} PRIVATE -Wno-maybe-uninitialized)
  endif()
  if(ALIGND_WERROR)
    target_compile_options(${target} PRIVATE -Werror)
  endif()
endfunction()

# alignd_not_per_pixel(<target>...): code that never touches a pixel (command
# lines, configuration, the health socket, status views) is compiled at -O0 in
# the AddressSanitizer build: the same checks at about 60 % of the compile
# time (session_replay.cpp: 12.7 s instead of 22.3 s at -O1). The per-pixel
# code keeps -O1 there, so that the sanitizer tests run at a usable speed.
function(alignd_not_per_pixel)
  if(ALIGND_SANITIZE STREQUAL "address")
    foreach(target IN LISTS ARGN)
      target_compile_options(${target} PRIVATE -O0)
    endforeach()
  endif()
endfunction()
