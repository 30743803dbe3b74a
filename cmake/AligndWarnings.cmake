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
