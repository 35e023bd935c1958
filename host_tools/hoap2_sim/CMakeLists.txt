# hoap2_sim: the simulated Hoap2 joint server (C++17 + Eigen, LCM). Added by the top-level CMakeLists.txt
# when the LCM message types (dsm_lcmtypes_cpp) are available.
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(nlohmann_json 3 REQUIRED)

add_executable(hoap2_sim
  main.cpp
  options.cpp
  kinematics.cpp
  servo.cpp
  bucket_scene.cpp
  simulator.cpp
  lcm_server.cpp)
target_compile_features(hoap2_sim PRIVATE cxx_std_17)
target_compile_options(hoap2_sim PRIVATE -Wall -Wextra -Werror -Wshadow -Wpedantic -Wconversion
  -Wdouble-promotion -Wold-style-cast)
target_compile_definitions(hoap2_sim PRIVATE
  HOAP2_DEFAULT_ROBOT_FILE="${CMAKE_SOURCE_DIR}/host_tools/dsmod/core/robots/hoap2.json")
target_link_libraries(hoap2_sim PRIVATE dsm_lcmtypes_cpp Eigen3::Eigen nlohmann_json::nlohmann_json)
# lcm-gen's C++ headers do not pass -Wshadow (a field named `offset`): include them as system headers.
get_target_property(_dsm_lcm_inc dsm_lcmtypes_cpp INTERFACE_INCLUDE_DIRECTORIES)
target_include_directories(hoap2_sim SYSTEM PRIVATE ${_dsm_lcm_inc})
# liblcm lives in the venv's site-packages: keep it on the run path of the built binary.
set_target_properties(hoap2_sim PROPERTIES BUILD_RPATH "${DSM_LCM_LIB_DIR}")
