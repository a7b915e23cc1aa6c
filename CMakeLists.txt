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

# The library: header-mostly; src/ holds the non-template parts, one .cpp per header that needs one.
file(GLOB_RECURSE MEPNAV_SOURCES CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/src/*.cpp)
add_library(mepnav ${MEPNAV_SOURCES})
add_library(mepnav::mepnav ALIAS mepnav)
target_include_directories(mepnav PUBLIC
  $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}/include>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_compile_features(mepnav PUBLIC cxx_std_17)
target_link_libraries(mepnav PUBLIC
  Eigen3::Eigen ${OpenCV_LIBS} Ceres::ceres yaml-cpp nlohmann_json::nlohmann_json Threads::Threads)
target_include_directories(mepnav SYSTEM PUBLIC ${OpenCV_INCLUDE_DIRS})
if(MEPNAV_NATIVE)
  target_compile_options(mepnav PUBLIC -march=native)
endif()
if(CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
  target_compile_options(mepnav PRIVATE -Wall -Wextra -Wpedantic -Wno-missing-field-initializers)
endif()
set_target_properties(mepnav PROPERTIES VERSION ${PROJECT_VERSION} EXPORT_NAME mepnav)

if(MEPNAV_BUILD_TOOLS)
  find_package(CLI11 REQUIRED)
  # One thin main per CLI: tools/mepnav-NAME.cpp becomes the executable mepnav-NAME.
  file(GLOB MEPNAV_TOOL_SOURCES CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/tools/mepnav-*.cpp)
  set(MEPNAV_TOOLS "")
  foreach(src ${MEPNAV_TOOL_SOURCES})
    get_filename_component(name ${src} NAME_WE)
    add_executable(${name} ${src} ${PROJECT_SOURCE_DIR}/tools/cli_common.hpp)
    target_link_libraries(${name} PRIVATE mepnav::mepnav CLI11::CLI11)
    list(APPEND MEPNAV_TOOLS ${name})
  endforeach()
  # Writes the example run shipped in examples/data/example_run (not installed).
  add_executable(make_example_run ${PROJECT_SOURCE_DIR}/scripts/make_example_run.cpp)
  target_link_libraries(make_example_run PRIVATE mepnav::mepnav)
endif()

if(MEPNAV_INSTALL)
  install(TARGETS mepnav EXPORT mepnavTargets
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
