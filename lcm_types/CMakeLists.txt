# LCM message types: lcm-gen makes C (for the desktop node) and C++ (for the simulator) at build time.
# liblcm and lcm-gen come from the pip `lcm` wheel in the repository's .venv.
execute_process(
  COMMAND "${DSM_PYTHON}" -c "import lcm, os; print(os.path.dirname(os.path.dirname(lcm.__file__)))"
  OUTPUT_VARIABLE DSM_SITE_PACKAGES OUTPUT_STRIP_TRAILING_WHITESPACE RESULT_VARIABLE _rc ERROR_QUIET)
if(NOT _rc EQUAL 0 OR NOT EXISTS "${DSM_SITE_PACKAGES}/lib/lcm/cmake/lcmConfig.cmake")
  message(WARNING "lcm wheel not found through ${DSM_PYTHON}: LCM node and simulator are not built. "
                  "Run scripts/setup.sh first.")
  return()
endif()
set(lcm_DIR "${DSM_SITE_PACKAGES}/lib/lcm/cmake")
find_package(lcm REQUIRED CONFIG)
get_filename_component(_venv_bin "${DSM_PYTHON}" DIRECTORY)
find_program(LCM_GEN lcm-gen HINTS "${_venv_bin}" REQUIRED)
set(DSM_LCM_LIB_DIR "${DSM_SITE_PACKAGES}/lib" CACHE INTERNAL "")

file(GLOB DSM_LCM_TYPES CONFIGURE_DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/*.lcm")
set(_gen "${CMAKE_CURRENT_BINARY_DIR}/gen")
set(_c_sources "")
set(_cpp_headers "")
foreach(_t ${DSM_LCM_TYPES})
  get_filename_component(_name "${_t}" NAME_WE)
  list(APPEND _c_sources "${_gen}/c/dsm_${_name}.c")
  list(APPEND _cpp_headers "${_gen}/cpp/dsm/${_name}.hpp")
endforeach()
add_custom_command(
  OUTPUT ${_c_sources} ${_cpp_headers}
  COMMAND ${CMAKE_COMMAND} -E make_directory "${_gen}/c" "${_gen}/cpp"
  COMMAND "${LCM_GEN}" -c --c-cpath "${_gen}/c" --c-hpath "${_gen}/c" ${DSM_LCM_TYPES}
  COMMAND "${LCM_GEN}" -x --cpp-hpath "${_gen}/cpp" ${DSM_LCM_TYPES}
  DEPENDS ${DSM_LCM_TYPES}
  COMMENT "lcm-gen: C and C++ message types")

add_library(dsm_lcmtypes_c STATIC ${_c_sources})
target_include_directories(dsm_lcmtypes_c PUBLIC "${_gen}/c")
target_link_libraries(dsm_lcmtypes_c PUBLIC lcm)
set_target_properties(dsm_lcmtypes_c PROPERTIES POSITION_INDEPENDENT_CODE ON C_STANDARD 99)

add_custom_target(dsm_lcmtypes_cpp_gen DEPENDS ${_cpp_headers})
add_library(dsm_lcmtypes_cpp INTERFACE)
add_dependencies(dsm_lcmtypes_cpp dsm_lcmtypes_cpp_gen)
target_include_directories(dsm_lcmtypes_cpp INTERFACE "${_gen}/cpp")
target_link_libraries(dsm_lcmtypes_cpp INTERFACE lcm)
