# dsmod firmware: the plain-C11, malloc-free runtime (libdsm), its C unit tests, and the board image.
#
# Targets: dsm (static libdsm.a), dsm_shared (libdsm.so, or libdsm_f32.so in float; host only: the cffi
# parity tests load it),
# dsm_noalloc_check (link proof that no allocator is referenced), C tests under ctest (host only),
# firmware/board (cross builds only).

set(DSM_FIRMWARE_DIR "${CMAKE_CURRENT_SOURCE_DIR}")
set(DSM_SOURCES
  src/dsm_crc32.c
  src/dsm_info.c
  src/dsm_model.c
  src/dsm_kinematics.c
  src/dsm_gmr.c
  src/dsm_dynamics.c
  src/dsm_linalg.c
  src/dsm_controller.c
  src/dsm_modulation.c
  src/dsm_field.c
  src/dsm_obstacle.c
  src/dsm_math.c)

# Warnings are errors in both precisions.
set(DSM_C_WARNINGS -Wall -Wextra -Werror -Wconversion -Wdouble-promotion -Wshadow -Wvla -Wpedantic
    -Wstrict-prototypes -Wmissing-prototypes -Wcast-qual -Wundef -Wframe-larger-than=8192)

set(DSM_PUBLIC_DEFS
  DSM_MAX_COMPONENTS=${DSM_MAX_COMPONENTS}
  DSM_MAX_JOINTS=${DSM_MAX_JOINTS}
  DSM_MAX_EFFECTORS=${DSM_MAX_EFFECTORS})
if(DSM_REAL_FLOAT)
  list(APPEND DSM_PUBLIC_DEFS DSM_REAL_FLOAT=1)
endif()

# The tick's sources get their own optimisation level (after the build type's flags, so it wins): speed for
# the controller tick while the rest (loader, info) keeps the build type's. Default: -O3 on Release builds
# (the host presets); MinSizeRel (the Cortex-M4F image) keeps -Os, which there gives the fewest instructions
# per tick (-O2 and -O3 measured more, and 3-12 KiB more flash); Debug (sanitizer builds) keeps -O0. Set
# DSM_TICK_OPT to override ("none" for the build type's own). DSM_TICK_ARCH adds target flags to the same
# sources, e.g. -march=x86-64-v3 on an AVX2 machine: the same results bit for bit (ISO C, no contraction into
# FMA), fewer instructions (three-operand forms), but the library then runs only on such CPUs.
set(DSM_TICK_SOURCES src/dsm_gmr.c src/dsm_kinematics.c src/dsm_linalg.c src/dsm_dynamics.c src/dsm_controller.c
    src/dsm_modulation.c src/dsm_field.c src/dsm_obstacle.c src/dsm_math.c)
set(DSM_TICK_OPT "" CACHE STRING "Optimisation flag of the tick's sources (empty: by build type, none: off)")
set(DSM_TICK_ARCH "" CACHE STRING "Target flags of the tick's sources, e.g. -march=x86-64-v3 (empty: none)")
set(_dsm_tick_opt "${DSM_TICK_OPT}")
if(_dsm_tick_opt STREQUAL "")
  if(CMAKE_BUILD_TYPE STREQUAL "Release")
    set(_dsm_tick_opt -O3)
  endif()
elseif(_dsm_tick_opt STREQUAL "none")
  set(_dsm_tick_opt "")
endif()
set(_dsm_tick_flags ${_dsm_tick_opt} ${DSM_TICK_ARCH})
if(_dsm_tick_flags)
  set_source_files_properties(${DSM_TICK_SOURCES} PROPERTIES COMPILE_OPTIONS "${_dsm_tick_flags}")
  # the FK's straight-line chain: the SLP vectorizer's pairing costs more shuffles than it saves (measured
  # -80 instructions per tick without it on x86-64)
  if(_dsm_tick_opt STREQUAL "-O3" AND CMAKE_C_COMPILER_ID STREQUAL "GNU")
    set_source_files_properties(src/dsm_kinematics.c PROPERTIES
                                COMPILE_OPTIONS "${_dsm_tick_flags};-fno-tree-slp-vectorize")
  endif()
endif()

add_library(dsm_obj OBJECT ${DSM_SOURCES})
target_include_directories(dsm_obj PUBLIC "${DSM_FIRMWARE_DIR}/include")
target_compile_definitions(dsm_obj PUBLIC ${DSM_PUBLIC_DEFS})
target_compile_options(dsm_obj PRIVATE ${DSM_C_WARNINGS})
if(CMAKE_CROSSCOMPILING)
  # -fstack-usage + call graph for the worst-stack report of the tick functions (cmake/dsm_stack.py)
  target_compile_options(dsm_obj PRIVATE -fstack-usage -fcallgraph-info=su)
else()
  set_target_properties(dsm_obj PROPERTIES POSITION_INDEPENDENT_CODE ON)
endif()

add_library(dsm STATIC $<TARGET_OBJECTS:dsm_obj>)
set_target_properties(dsm PROPERTIES OUTPUT_NAME dsm)
target_include_directories(dsm PUBLIC "${DSM_FIRMWARE_DIR}/include")
target_compile_definitions(dsm PUBLIC ${DSM_PUBLIC_DEFS})
if(NOT CMAKE_CROSSCOMPILING)
  target_link_libraries(dsm PUBLIC m)
endif()
add_library(dsm::dsm ALIAS dsm)

if(NOT CMAKE_CROSSCOMPILING)
  # libdsm.so (double) / libdsm_f32.so (float): distinct sonames, so that one process (the parity tests)
  # can load both precisions side by side
  add_library(dsm_shared SHARED $<TARGET_OBJECTS:dsm_obj>)
  set_target_properties(dsm_shared PROPERTIES OUTPUT_NAME "dsm$<$<BOOL:${DSM_REAL_FLOAT}>:_f32>")
  target_include_directories(dsm_shared PUBLIC "${DSM_FIRMWARE_DIR}/include")
  target_compile_definitions(dsm_shared PUBLIC ${DSM_PUBLIC_DEFS})
  target_link_libraries(dsm_shared PUBLIC m)
  # for cruntime.py: the build facts the cffi module must be compiled with
  file(GENERATE OUTPUT "${CMAKE_CURRENT_BINARY_DIR}/dsm_build.json" CONTENT
"{\"real\": \"$<IF:$<BOOL:${DSM_REAL_FLOAT}>,f32,f64>\", \"max_components\": ${DSM_MAX_COMPONENTS}, \
\"max_joints\": ${DSM_MAX_JOINTS}, \"max_effectors\": ${DSM_MAX_EFFECTORS}, \
\"sanitize\": $<IF:$<BOOL:${DSM_SANITIZE}>,true,false>, \"library\": \"$<TARGET_FILE:dsm_shared>\", \
\"include\": \"${DSM_FIRMWARE_DIR}/include\", \"c_compiler\": \"${CMAKE_C_COMPILER}\"}
")
endif()

# ---- no allocator: proof by link and by symbol table ---------------------------------------------
include("${CMAKE_SOURCE_DIR}/cmake/DsmNoAlloc.cmake")
dsm_add_noalloc_checks(dsm)

if(NOT CMAKE_CROSSCOMPILING)
  add_subdirectory(tests)
endif()

if(CMAKE_CROSSCOMPILING AND EXISTS "${DSM_FIRMWARE_DIR}/board/CMakeLists.txt")
  add_subdirectory(board)
endif()
