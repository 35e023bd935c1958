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
add_executable(dsm_node dsm_node.c node_control.c node_repertoire.c)
target_link_libraries(dsm_node PRIVATE ${_dsm_runtime} dsm_lcmtypes_c Threads::Threads m)
target_compile_options(dsm_node PRIVATE -Wall -Wextra -Werror -Wconversion -Wdouble-promotion -Wshadow -Wvla)
set_target_properties(dsm_node PROPERTIES C_STANDARD 11 C_STANDARD_REQUIRED ON C_EXTENSIONS OFF
                                          BUILD_RPATH "${DSM_LCM_LIB_DIR}")

# dsm_node_f32: the same node on the runtime in float, the board's precision, so that a float blob (dsmod
# export --real f32) runs in the LCM loop too (dsmod sim picks the node by the blob's real type). Built from
# the runtime's own sources (those of the firmware's dsm_obj) with DSM_REAL_FLOAT=1, into a library of its
# own; in a float build dsm_node is that node already.
set(_dsm_nodes "\"dsm_node\": \"$<IF:$<BOOL:${DSM_REAL_FLOAT}>,f32,f64>\"")
if(NOT DSM_REAL_FLOAT AND TARGET dsm_obj)
  get_target_property(_dsm_src dsm_obj SOURCES)
  get_target_property(_dsm_dir dsm_obj SOURCE_DIR)
  get_target_property(_dsm_opts dsm_obj COMPILE_OPTIONS)
  set(_dsm_f32_src "")
  foreach(_s IN LISTS _dsm_src)
    if(IS_ABSOLUTE "${_s}")
      list(APPEND _dsm_f32_src "${_s}")
    else()
      list(APPEND _dsm_f32_src "${_dsm_dir}/${_s}")
    endif()
  endforeach()
  add_library(dsm_node_f32_runtime STATIC ${_dsm_f32_src})
  target_include_directories(dsm_node_f32_runtime PUBLIC "${_dsm_dir}/include")
  target_compile_definitions(dsm_node_f32_runtime PUBLIC DSM_MAX_COMPONENTS=${DSM_MAX_COMPONENTS}
                             DSM_MAX_JOINTS=${DSM_MAX_JOINTS} DSM_MAX_EFFECTORS=${DSM_MAX_EFFECTORS} DSM_REAL_FLOAT=1)
  if(_dsm_opts)
    target_compile_options(dsm_node_f32_runtime PRIVATE ${_dsm_opts})
  endif()
  set_target_properties(dsm_node_f32_runtime PROPERTIES C_STANDARD 11 C_STANDARD_REQUIRED ON C_EXTENSIONS OFF)
  target_link_libraries(dsm_node_f32_runtime PUBLIC m)

  add_executable(dsm_node_f32 dsm_node.c node_control.c node_repertoire.c)
  target_link_libraries(dsm_node_f32 PRIVATE dsm_node_f32_runtime dsm_lcmtypes_c Threads::Threads m)
  target_compile_options(dsm_node_f32 PRIVATE -Wall -Wextra -Werror -Wconversion -Wdouble-promotion -Wshadow -Wvla)
  set_target_properties(dsm_node_f32 PROPERTIES C_STANDARD 11 C_STANDARD_REQUIRED ON C_EXTENSIONS OFF
                                                BUILD_RPATH "${DSM_LCM_LIB_DIR}")
  string(APPEND _dsm_nodes ", \"dsm_node_f32\": \"f32\"")
endif()
# the real type of each node built here, for dsmod.loop.sim.node_real
file(GENERATE OUTPUT "${CMAKE_CURRENT_BINARY_DIR}/dsm_nodes.json" CONTENT "{${_dsm_nodes}}\n")
