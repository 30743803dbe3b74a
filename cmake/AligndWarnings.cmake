# alignd_set_warnings(<target>): the warning set of alignd's own targets.
function(alignd_set_warnings target)
  target_compile_options(${target} PRIVATE -Wall -Wextra -Wshadow -Wnon-virtual-dtor -Wpedantic)
  if(ALIGND_WERROR)
    target_compile_options(${target} PRIVATE -Werror)
  endif()
endfunction()
