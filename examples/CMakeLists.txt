# Builds against an *installed* mepnav, the way a robot stack would:
#   cmake -S examples -B build-examples -DCMAKE_PREFIX_PATH=/path/to/prefix && cmake --build build-examples
cmake_minimum_required(VERSION 3.16)
project(mepnav_examples LANGUAGES CXX)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()
find_package(mepnav 0.1 REQUIRED)

# Every examples/*.cpp is one program; `cmake --build . --target run_examples` runs them all. Each
# links only the modules it needs (the per-module targets are the contract a robot stack relies on:
# robot_loop and custom_reward need the planner and the network, not the simulator, the trainer or
# Ceres); MEPNAV_EXAMPLE_TARGETS_<name> names them, the whole package is the default.
set(MEPNAV_EXAMPLE_TARGETS_robot_loop mepnav::plan)
set(MEPNAV_EXAMPLE_TARGETS_custom_reward mepnav::plan)
set(MEPNAV_EXAMPLE_TARGETS_canonical_rollout mepnav::core)
file(GLOB EXAMPLE_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
set(EXAMPLE_RUNS "")
foreach(src ${EXAMPLE_SOURCES})
  get_filename_component(name ${src} NAME_WE)
  add_executable(${name} ${src})
  if(DEFINED MEPNAV_EXAMPLE_TARGETS_${name})
    target_link_libraries(${name} PRIVATE ${MEPNAV_EXAMPLE_TARGETS_${name}})
  else()
    target_link_libraries(${name} PRIVATE mepnav::mepnav)
  endif()
  add_custom_target(run_${name} COMMAND ${name} DEPENDS ${name} COMMENT "running example ${name}")
  list(APPEND EXAMPLE_RUNS run_${name})
endforeach()
add_custom_target(run_examples DEPENDS ${EXAMPLE_RUNS})
