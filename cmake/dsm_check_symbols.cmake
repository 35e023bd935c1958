# cmake -DNM=<nm> -DLIB=<archive> [-DREAL_FLOAT=ON] -P dsm_check_symbols.cmake
cmake_policy(VERSION 3.20)
# Every undefined symbol of LIB must be on the allow-list below; an allocator never is.
execute_process(COMMAND "${NM}" -u "${LIB}" RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE err)
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "nm failed on ${LIB}: ${err}")
endif()
# symbols defined inside LIB itself (references between its members) are fine
execute_process(COMMAND "${NM}" --defined-only -g "${LIB}" OUTPUT_VARIABLE defs)
string(REGEX MATCHALL "[0-9a-fA-F]+ [A-Za-z] [^\n]+" _defs "${defs}")
set(_own "")
foreach(_d ${_defs})
  if(_d MATCHES "^[0-9a-fA-F]+ [A-Za-z] (.+)$")
    list(APPEND _own "${CMAKE_MATCH_1}")
  endif()
endforeach()
# REAL_FLOAT=ON (the float build): only the f-suffixed libm functions, and no soft-float double helper
# (__aeabi_dadd, __aeabi_f2d, ...): proof that no double arithmetic crept into the float build.
if(REAL_FLOAT)
  set(_libm "^(exp|log|sqrt|sin|cos|sincos|fabs)f$")
else()
  set(_libm "^(exp|log|sqrt|sin|cos|sincos|fabs)f?$")
endif()
set(_allowed
  "${_libm}"
  "^mem(cpy|cmp|set|move)$"
  "^__(asan|ubsan|sanitizer|lsan)_"
  "^__aeabi_(mem(cpy|set|clr|move)[48]?|u?idiv(mod)?|u?ldivmod|llsl|llsr|lasr|lmul)$"
  "^_GLOBAL_OFFSET_TABLE_$"
  "^__stack_chk_(fail|guard)$"
  "^__errno(_location)?$"
  "^__isinf|^__isnan|^__fpclassify")
string(REPLACE "\n" ";" _lines "${out}")
set(_bad "")
set(_seen "")
foreach(_l ${_lines})
  string(STRIP "${_l}" _l)
  if(_l MATCHES "^U (.+)$")
    set(_sym "${CMAKE_MATCH_1}")
    if("${_sym}" IN_LIST _own)
      continue()
    endif()
    list(APPEND _seen "${_sym}")
    set(_ok FALSE)
    foreach(_p ${_allowed})
      if(_sym MATCHES "${_p}")
        set(_ok TRUE)
      endif()
    endforeach()
    if(NOT _ok)
      list(APPEND _bad "${_sym}")
    endif()
  endif()
endforeach()
list(REMOVE_DUPLICATES _seen)
if(_bad)
  list(REMOVE_DUPLICATES _bad)
  message(FATAL_ERROR "libdsm references symbols outside the allow-list (allocator or other): ${_bad}")
endif()
list(LENGTH _seen _ns)
message(STATUS "libdsm undefined symbols (${_ns}, all allowed): ${_seen}")
