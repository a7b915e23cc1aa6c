find_package(benchmark REQUIRED)
# tests/benchmarks/bench_NAME.cpp becomes the executable bench_NAME (Google Benchmark; run with
# --benchmark_format=json). Speed is measured here, never asserted in a timed test.
file(GLOB MEPNAV_BENCH_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/bench_*.cpp)
foreach(src ${MEPNAV_BENCH_SOURCES})
  get_filename_component(name ${src} NAME_WE)
  add_executable(${name} ${src})
  target_link_libraries(${name} PRIVATE mepnav::mepnav benchmark::benchmark benchmark::benchmark_main)
  target_compile_definitions(${name} PRIVATE MEPNAV_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
endforeach()
