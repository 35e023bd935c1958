# Proof that the runtime references no allocator (no malloc/calloc/realloc/free/...; DESIGN.md "Fixed sizes").
#
# dsm_add_noalloc_checks(<static lib target>) adds:
#  1. dsm_noalloc_symbols (ALL, every build incl. the cross build): the undefined symbols of the static
#     library must all be on an allow-list (libm, mem*, compiler/sanitizer helpers); anything else, an
#     allocator in particular, fails the build (cmake/dsm_check_symbols.cmake). In the float build the
#     allow-list has only float libm and no soft-double helper: no double arithmetic.
#  2. host only: dsm_noalloc_check (ALL), an executable that links the WHOLE archive with
#     -Wl,--wrap=<allocator> for every allocator and defines no __wrap_<allocator>: any reference to an
#     allocator from the runtime is an undefined symbol and fails the link.
#  3. host only, ctest: noalloc_link_negative builds dsm_noalloc_negative (the same link plus one object
#     that calls malloc) and requires that it fails on __wrap_malloc: the check can fail.
set(DSM_ALLOCATORS malloc calloc realloc free aligned_alloc posix_memalign memalign valloc pvalloc
    reallocarray strdup strndup sbrk _sbrk _malloc_r _calloc_r _realloc_r _free_r)

function(dsm_add_noalloc_checks lib)
  set(_dir "${CMAKE_SOURCE_DIR}/cmake")
  add_custom_target(dsm_noalloc_symbols ALL
    COMMAND "${CMAKE_COMMAND}" -DNM=${CMAKE_NM} -DLIB=$<TARGET_FILE:${lib}> -DREAL_FLOAT=${DSM_REAL_FLOAT}
            -P "${_dir}/dsm_check_symbols.cmake"
    DEPENDS ${lib}
    COMMENT "Checking the undefined symbols of libdsm (no allocator)"
    VERBATIM)
  if(CMAKE_CROSSCOMPILING)
    return()
  endif()
  set(_wrap "")
  foreach(_a ${DSM_ALLOCATORS})
    string(APPEND _wrap ",--wrap=${_a}")
  endforeach()
  set(_wrap "-Wl${_wrap}")
  add_executable(dsm_noalloc_check "${_dir}/noalloc_main.c")
  target_link_libraries(dsm_noalloc_check PRIVATE
    "-Wl,--whole-archive" $<TARGET_FILE:${lib}> "-Wl,--no-whole-archive" m)
  target_include_directories(dsm_noalloc_check PRIVATE "${CMAKE_SOURCE_DIR}/firmware/include")
  target_link_options(dsm_noalloc_check PRIVATE "${_wrap}")
  add_dependencies(dsm_noalloc_check ${lib})

  add_library(dsm_noalloc_bad STATIC EXCLUDE_FROM_ALL "${_dir}/noalloc_bad.c")
  add_executable(dsm_noalloc_negative EXCLUDE_FROM_ALL "${_dir}/noalloc_main.c")
  target_compile_definitions(dsm_noalloc_negative PRIVATE DSM_NOALLOC_NEGATIVE=1)
  target_link_libraries(dsm_noalloc_negative PRIVATE
    "-Wl,--whole-archive" $<TARGET_FILE:${lib}> $<TARGET_FILE:dsm_noalloc_bad> "-Wl,--no-whole-archive" m)
  add_dependencies(dsm_noalloc_negative dsm_noalloc_bad)
  target_include_directories(dsm_noalloc_negative PRIVATE "${CMAKE_SOURCE_DIR}/firmware/include")
  target_link_options(dsm_noalloc_negative PRIVATE "${_wrap}")
  add_dependencies(dsm_noalloc_negative ${lib})

  add_test(NAME noalloc_link_check COMMAND dsm_noalloc_check)
  add_test(NAME noalloc_link_negative
    COMMAND "${CMAKE_COMMAND}" -DBUILD_DIR=${CMAKE_BINARY_DIR} -DTARGET=dsm_noalloc_negative
            -DEXPECT=__wrap_malloc -P "${_dir}/dsm_expect_link_failure.cmake")
  add_test(NAME noalloc_symbols_negative
    COMMAND "${CMAKE_COMMAND}" -DNM=${CMAKE_NM} -DLIB=$<TARGET_FILE:dsm_noalloc_bad>
            -P "${_dir}/dsm_check_symbols.cmake")
  set_tests_properties(noalloc_symbols_negative PROPERTIES WILL_FAIL TRUE DEPENDS noalloc_link_negative)
endfunction()
