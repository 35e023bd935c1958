# The MPS2 AN386 (Cortex-M4F) board image: a compiled-in Hoap2 reach model, a whole reproduction against
# the ideal plant, the trajectory over semihosting (DESIGN.md "Board image"). Cross builds only.
#
# The model is trained from the shipped demonstrations and exported with the repository's .venv python
# (another model: -DDSM_BOARD_DEMOS=data/panda/demos -DDSM_BOARD_ROBOT=data/robots/panda.json -DDSM_BOARD_K=16):
#   dsmod train data/demos/hoap2_reach --robot hoap2 -K 6 -o hoap2_reach.npz
#   dsmod export hoap2_reach.npz -o dsm_params.bin --header dsm_params.h --real f32
# dsm_params.bin stays next to the image: tests/test_board_qemu.py runs the same blob in the host float build.
set(_b "${CMAKE_CURRENT_BINARY_DIR}")
set(DSM_BOARD_DEMOS "${CMAKE_SOURCE_DIR}/data/demos/hoap2_reach" CACHE PATH "Demonstrations of the board's model")
set(DSM_BOARD_K 6 CACHE STRING "GMM components of the board's model")
set(DSM_BOARD_ROBOT hoap2 CACHE STRING "Robot of the board's model (dsmod train --robot: a name or a description file)")
file(GLOB _demo_files CONFIGURE_DEPENDS "${DSM_BOARD_DEMOS}/*")
file(GLOB_RECURSE _dsmod_py CONFIGURE_DEPENDS "${CMAKE_SOURCE_DIR}/host_tools/dsmod/*.py")

add_custom_command(
  OUTPUT "${_b}/hoap2_reach.npz"
  COMMAND "${DSM_PYTHON}" -m dsmod.cli train "${DSM_BOARD_DEMOS}" --robot "${DSM_BOARD_ROBOT}" -K ${DSM_BOARD_K}
          -o "${_b}/hoap2_reach.npz" -q
  DEPENDS ${_demo_files} ${_dsmod_py}
  WORKING_DIRECTORY "${CMAKE_SOURCE_DIR}"
  COMMENT "Training the board's model (dsmod train, K=${DSM_BOARD_K})"
  VERBATIM)
add_custom_command(
  OUTPUT "${_b}/dsm_params.h" "${_b}/dsm_params.bin"
  COMMAND "${DSM_PYTHON}" -m dsmod.cli export "${_b}/hoap2_reach.npz" -o "${_b}/dsm_params.bin"
          --header "${_b}/dsm_params.h" --real f32
  DEPENDS "${_b}/hoap2_reach.npz" ${_dsmod_py}
  WORKING_DIRECTORY "${CMAKE_SOURCE_DIR}"
  COMMENT "Exporting the board's model (dsmod export --header, f32)"
  VERBATIM)
add_custom_target(dsm_board_params DEPENDS "${_b}/dsm_params.h" "${_b}/dsm_params.bin")

add_executable(dsm_board main.c startup.c)
set_target_properties(dsm_board PROPERTIES OUTPUT_NAME dsm_board SUFFIX ".elf")
add_dependencies(dsm_board dsm_board_params)
target_include_directories(dsm_board PRIVATE "${_b}")
target_link_libraries(dsm_board PRIVATE dsm m)
target_compile_options(dsm_board PRIVATE ${DSM_C_WARNINGS} -fstack-usage -fcallgraph-info=su)
target_link_options(dsm_board PRIVATE
  -nostartfiles --specs=nano.specs --specs=rdimon.specs
  "-T${CMAKE_CURRENT_SOURCE_DIR}/mps2_an386.ld" "-Wl,-Map=${_b}/dsm_board.map")
set_target_properties(dsm_board PROPERTIES LINK_DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/mps2_an386.ld")

# Flash / static RAM (arm-none-eabi-size) and the worst stack of the tick functions (-fstack-usage and
# -fcallgraph-info: the call graph must be acyclic, i.e. no recursion), printed after every build.
add_custom_command(TARGET dsm_board POST_BUILD
  COMMAND "${DSM_PYTHON}" "${CMAKE_SOURCE_DIR}/cmake/dsm_stack.py"
          --size "${CMAKE_SIZE}" --elf "$<TARGET_FILE:dsm_board>"
          --objdir "${CMAKE_BINARY_DIR}/firmware/CMakeFiles/dsm_obj.dir"
          --objdir "${CMAKE_CURRENT_BINARY_DIR}/CMakeFiles/dsm_board.dir"
          --report "${_b}/dsm_board_report.txt"
  VERBATIM)
