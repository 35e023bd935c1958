# dsm_node: the desktop "board" — the firmware runtime behind LCM (added by the top-level CMakeLists.txt
# when the LCM C types, target dsm_lcmtypes_c, can be generated).
set(_dsm_runtime "")
foreach(_t dsm dsm_static dsm_runtime)
  if(TARGET ${_t})
    set(_dsm_runtime ${_t})
    break()
  endif()
endforeach()
if(NOT _dsm_runtime)
  message(WARNING "firmware runtime library target not found: dsm_node is not built")
  return()
endif()

find_package(Threads REQUIRED)
add_executable(dsm_node dsm_node.c)
target_link_libraries(dsm_node PRIVATE ${_dsm_runtime} dsm_lcmtypes_c Threads::Threads m)
target_compile_options(dsm_node PRIVATE -Wall -Wextra -Werror -Wconversion -Wdouble-promotion -Wshadow -Wvla)
set_target_properties(dsm_node PROPERTIES C_STANDARD 11 C_STANDARD_REQUIRED ON C_EXTENSIONS OFF
                                          BUILD_RPATH "${DSM_LCM_LIB_DIR}")
