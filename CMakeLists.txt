cmake_minimum_required(VERSION 3.16)
project(mepnav VERSION 0.1.0 LANGUAGES CXX
  DESCRIPTION "Learned off-road navigation by model error prediction")

# Top level or subproject? Install rules, tests and tools default on only at top level.
if(CMAKE_SOURCE_DIR STREQUAL PROJECT_SOURCE_DIR)
  set(MEPNAV_TOP_LEVEL ON)
else()
  set(MEPNAV_TOP_LEVEL OFF)
endif()

option(MEPNAV_BUILD_TESTS "Build the GoogleTest suite" ${MEPNAV_TOP_LEVEL})
option(MEPNAV_BUILD_BENCHMARKS "Build the Google Benchmark targets" ${MEPNAV_TOP_LEVEL})
option(MEPNAV_BUILD_TOOLS "Build the mepnav-* command-line tools" ${MEPNAV_TOP_LEVEL})
option(MEPNAV_INSTALL "Generate install rules" ${MEPNAV_TOP_LEVEL})
# Eigen without AVX2/FMA (or AVX-512) runs several times slower; a source build targets the CPU it
# is built on. The flag is a PUBLIC usage requirement: code that includes mepnav headers must see the
# same Eigen vectorisation (EIGEN_MAX_ALIGN_BYTES differs between SSE, AVX and AVX-512, and mixing
# them breaks the ABI of fixed-size Eigen members). Turn it off for a portable package.
option(MEPNAV_NATIVE "Compile for the build machine's CPU (-march=native)" ON)

# libFuzzer targets (tests/fuzz, docs/reliability.md). Needs clang and libclang-rt-dev; the whole
# build (library included) is instrumented for coverage, ASan and UBSan, so use a build folder of its own.
option(MEPNAV_FUZZ "Build the libFuzzer targets in tests/fuzz (clang only)" OFF)
if(MEPNAV_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
    message(FATAL_ERROR "MEPNAV_FUZZ needs clang: -DCMAKE_CXX_COMPILER=clang++")
  endif()
  add_compile_options(-fsanitize=fuzzer-no-link,address,undefined -fno-sanitize-recover=undefined
                      -fno-omit-frame-pointer -g)
  add_link_options(-fsanitize=address,undefined)
endif()

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

include(GNUInstallDirs)
include(CMakePackageConfigHelpers)

find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(OpenCV 4 REQUIRED COMPONENTS core imgproc imgcodecs)
find_package(Ceres 2.1 REQUIRED)
find_package(yaml-cpp REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_package(Threads REQUIRED)
# Bag import (src/bag): sqlite3 for rosbag2 .db3, zstd / lz4 / bz2 for compressed chunks and messages.
find_package(SQLite3 REQUIRED)
find_package(BZip2 REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(MEPNAV_ZSTD REQUIRED libzstd)
pkg_check_modules(MEPNAV_LZ4 REQUIRED liblz4)

# The library: header-mostly; src/MODULE/ holds the non-template parts of include/mepnav/MODULE/.
# One static library per module of the data flow (docs/architecture.md, "Modules and targets"); a
# module links only the modules below it, so the layering is a link error, not a habit:
#   core        config, error, io/, model/, log/, camera, random   (no stage)
#   label       the model-error labeler (Eq. 1)                    -> core         (no network)
#   bag         ROS bags (rosbag2 sqlite3 / MCAP, ROS 1) -> run logs -> core
#   nn          layers, ModelErrorNet, safetensors, ErrorPredictor -> core         (no planning)
#   train       dataset, Trainer                                   -> nn
#   plan        MPPI, rewards, Navigator, overlay                  -> nn           (no simulator, no trainer)
#   calib       Ceres fit of the canonical model                   -> label, Ceres (the only Ceres user)
#   sim         world, robot, renderer, simulation, drivers, oracle -> plan, label
#   experiment  course, on-policy schedule, shadow oracle, report  -> sim, train
# mepnav::mepnav is the whole package (an INTERFACE target linking every module).
set(MEPNAV_MODULES "")
function(mepnav_add_module name)
  cmake_parse_arguments(M "" "" "SOURCES;DEPENDS" ${ARGN})
  if(NOT M_SOURCES)
    file(GLOB_RECURSE M_SOURCES CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/src/${name}/*.cpp)
  endif()
  add_library(mepnav_${name} STATIC ${M_SOURCES})
  add_library(mepnav::${name} ALIAS mepnav_${name})
  target_link_libraries(mepnav_${name} PUBLIC ${M_DEPENDS})
  if(CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
    target_compile_options(mepnav_${name} PRIVATE -Wall -Wextra -Wpedantic -Wno-missing-field-initializers)
  endif()
  set_target_properties(mepnav_${name} PROPERTIES VERSION ${PROJECT_VERSION} EXPORT_NAME ${name})
  set(MEPNAV_MODULES ${MEPNAV_MODULES} mepnav_${name} PARENT_SCOPE)
endfunction()

file(GLOB MEPNAV_CORE_SOURCES CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/src/*.cpp
     ${PROJECT_SOURCE_DIR}/src/io/*.cpp ${PROJECT_SOURCE_DIR}/src/model/*.cpp ${PROJECT_SOURCE_DIR}/src/log/*.cpp)
mepnav_add_module(core SOURCES ${MEPNAV_CORE_SOURCES}
  DEPENDS Eigen3::Eigen ${OpenCV_LIBS} yaml-cpp nlohmann_json::nlohmann_json Threads::Threads)
target_include_directories(mepnav_core PUBLIC
  $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}/include>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_include_directories(mepnav_core SYSTEM PUBLIC ${OpenCV_INCLUDE_DIRS})
target_compile_features(mepnav_core PUBLIC cxx_std_17)
if(MEPNAV_NATIVE)
  target_compile_options(mepnav_core PUBLIC -march=native)
endif()
mepnav_add_module(label DEPENDS mepnav::core)
# ROS bag import: sqlite3, zstd, lz4 and bz2 private (no public header includes them), by full library
# path so that the exported static library's link interface needs no extra find_dependency.
mepnav_add_module(bag DEPENDS mepnav::core)
target_include_directories(mepnav_bag PRIVATE ${SQLite3_INCLUDE_DIRS} ${BZIP2_INCLUDE_DIRS}
  ${MEPNAV_ZSTD_INCLUDE_DIRS} ${MEPNAV_LZ4_INCLUDE_DIRS})
target_link_libraries(mepnav_bag PRIVATE ${SQLite3_LIBRARIES} ${BZIP2_LIBRARIES}
  ${MEPNAV_ZSTD_LINK_LIBRARIES} ${MEPNAV_LZ4_LINK_LIBRARIES})
# The ONNX exporter (src/nn/onnx_export.cpp) is its own library below: only mepnav-export and its test
# need libonnx/protobuf.
file(GLOB MEPNAV_NN_SOURCES CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/src/nn/*.cpp)
list(FILTER MEPNAV_NN_SOURCES EXCLUDE REGEX "/src/nn/onnx_export\\.cpp$")
mepnav_add_module(nn SOURCES ${MEPNAV_NN_SOURCES} DEPENDS mepnav::core)
mepnav_add_module(train DEPENDS mepnav::nn)
mepnav_add_module(plan DEPENDS mepnav::nn)
mepnav_add_module(calib DEPENDS mepnav::label Ceres::ceres)
mepnav_add_module(sim DEPENDS mepnav::plan mepnav::label)
mepnav_add_module(experiment DEPENDS mepnav::sim mepnav::train)

add_library(mepnav INTERFACE)
add_library(mepnav::mepnav ALIAS mepnav)
target_link_libraries(mepnav INTERFACE ${MEPNAV_MODULES})
set_target_properties(mepnav PROPERTIES EXPORT_NAME mepnav)

# ONNX export (docs/scaling.md) with Debian's libonnx-dev + libprotobuf-dev; optional, so a machine
# without them still builds everything else (mepnav-export and test_onnx_export are then left out).
# Not part of mepnav::mepnav and not installed.
find_package(Protobuf QUIET)
find_package(ONNX QUIET CONFIG)
if(Protobuf_FOUND AND TARGET onnx AND TARGET onnx_proto)
  add_library(mepnav_onnx ${PROJECT_SOURCE_DIR}/src/nn/onnx_export.cpp)
  add_library(mepnav::onnx ALIAS mepnav_onnx)
  target_link_libraries(mepnav_onnx PUBLIC mepnav::nn PRIVATE onnx onnx_proto)
else()
  message(STATUS "ONNX export disabled: libonnx-dev / libprotobuf-dev not found (scripts/install-deps.sh)")
endif()

if(MEPNAV_BUILD_TOOLS)
  find_package(CLI11 REQUIRED)
  # One thin main per CLI: tools/mepnav-NAME.cpp becomes the executable mepnav-NAME.
  file(GLOB MEPNAV_TOOL_SOURCES CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/tools/mepnav-*.cpp)
  set(MEPNAV_TOOLS "")
  foreach(src ${MEPNAV_TOOL_SOURCES})
    get_filename_component(name ${src} NAME_WE)
    if(name STREQUAL "mepnav-export" AND NOT TARGET mepnav_onnx)
      continue()
    endif()
    add_executable(${name} ${src} ${PROJECT_SOURCE_DIR}/tools/cli_common.hpp)
    target_link_libraries(${name} PRIVATE mepnav::mepnav CLI11::CLI11)
    if(name STREQUAL "mepnav-export")
      target_link_libraries(${name} PRIVATE mepnav::onnx)
    endif()
    list(APPEND MEPNAV_TOOLS ${name})
  endforeach()
  # Writes the example run shipped in examples/data/example_run (not installed).
  add_executable(make_example_run ${PROJECT_SOURCE_DIR}/scripts/make_example_run.cpp)
  target_link_libraries(make_example_run PRIVATE mepnav::mepnav)
  # network.fc1_weights: bf16 against float on a trained network and datasets (not installed).
  add_executable(fc1_bf16_error ${PROJECT_SOURCE_DIR}/scripts/fc1_bf16_error.cpp)
  target_link_libraries(fc1_bf16_error PRIVATE mepnav::mepnav CLI11::CLI11)
endif()

if(MEPNAV_INSTALL)
  install(TARGETS mepnav ${MEPNAV_MODULES} EXPORT mepnavTargets
    ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
    LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR}
    RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
  install(DIRECTORY include/mepnav DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
  if(MEPNAV_BUILD_TOOLS AND MEPNAV_TOOLS)
    install(TARGETS ${MEPNAV_TOOLS} RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
  endif()
  set(MEPNAV_CMAKE_DIR ${CMAKE_INSTALL_LIBDIR}/cmake/mepnav)
  install(EXPORT mepnavTargets NAMESPACE mepnav:: DESTINATION ${MEPNAV_CMAKE_DIR})
  configure_package_config_file(cmake/mepnavConfig.cmake.in
    ${PROJECT_BINARY_DIR}/mepnavConfig.cmake INSTALL_DESTINATION ${MEPNAV_CMAKE_DIR})
  write_basic_package_version_file(${PROJECT_BINARY_DIR}/mepnavConfigVersion.cmake
    COMPATIBILITY SameMinorVersion)
  install(FILES ${PROJECT_BINARY_DIR}/mepnavConfig.cmake ${PROJECT_BINARY_DIR}/mepnavConfigVersion.cmake
    DESTINATION ${MEPNAV_CMAKE_DIR})
endif()

if(MEPNAV_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
  # test_example_run regenerates the shipped example run and compares it with the committed one.
  if(TARGET test_example_run AND TARGET make_example_run)
    add_dependencies(test_example_run make_example_run)
  endif()
endif()
if(MEPNAV_BUILD_BENCHMARKS)
  add_subdirectory(tests/benchmarks)
endif()
if(MEPNAV_FUZZ)
  add_subdirectory(tests/fuzz)
endif()
