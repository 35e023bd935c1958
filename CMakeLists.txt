cmake_minimum_required(VERSION 3.20)
project(dsmod LANGUAGES C CXX)

# ---- options --------------------------------------------------------------------------------------
option(DSM_REAL_FLOAT "dsm_real is float (ON) or double (OFF)" OFF)
option(DSM_BUILD_SIM "Build the LCM pieces: desktop controller node and the Hoap2 joint server" ON)
option(DSM_SANITIZE "Build with AddressSanitizer + UndefinedBehaviorSanitizer" OFF)
set(DSM_MAX_COMPONENTS 16 CACHE STRING "Compile-time maximum number of GMM components")
set(DSM_MAX_JOINTS 16 CACHE STRING "Compile-time maximum number of joints")
set(DSM_MAX_EFFECTORS 2 CACHE STRING "Compile-time maximum number of end-effectors")

set(CMAKE_C_STANDARD 11)
set(CMAKE_C_STANDARD_REQUIRED ON)
set(CMAKE_C_EXTENSIONS OFF)
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "" FORCE)
endif()

if(DSM_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=all)
  add_link_options(-fsanitize=address,undefined)
endif()

# The Python of the repository's .venv (the pip `lcm` wheel carries liblcm and its CMake package).
set(DSM_PYTHON "${CMAKE_SOURCE_DIR}/.venv/bin/python" CACHE FILEPATH "Python with the lcm wheel installed")

enable_testing()

if(EXISTS "${CMAKE_SOURCE_DIR}/firmware/CMakeLists.txt")
  add_subdirectory(firmware)
endif()

if(DSM_BUILD_SIM AND NOT CMAKE_CROSSCOMPILING)
  add_subdirectory(lcm_types)
  if(TARGET dsm_lcmtypes_c)
    if(EXISTS "${CMAKE_SOURCE_DIR}/firmware/desktop/CMakeLists.txt")
      add_subdirectory(firmware/desktop)
    endif()
    if(EXISTS "${CMAKE_SOURCE_DIR}/host_tools/hoap2_sim/CMakeLists.txt")
      add_subdirectory(host_tools/hoap2_sim)
    endif()
  endif()
endif()
