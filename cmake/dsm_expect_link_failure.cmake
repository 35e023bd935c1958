# cmake -DBUILD_DIR=... -DTARGET=... -DEXPECT=<text> -P dsm_expect_link_failure.cmake
cmake_policy(VERSION 3.20)
# Succeeds only if building TARGET fails AND the build output mentions EXPECT (a genuine link failure).
execute_process(COMMAND "${CMAKE_COMMAND}" --build "${BUILD_DIR}" --target "${TARGET}"
                RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE err)
if(rc EQUAL 0)
  message(FATAL_ERROR "${TARGET} linked although it references an allocator: the no-allocator check is broken")
endif()
string(FIND "${out}${err}" "${EXPECT}" pos)
if(pos EQUAL -1)
  message(FATAL_ERROR "${TARGET} failed, but not on ${EXPECT}:\n${out}${err}")
endif()
message(STATUS "${TARGET} fails to link on ${EXPECT}, as it must")
