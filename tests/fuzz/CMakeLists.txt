# One libFuzzer executable per parser of outside data: tests/fuzz/fuzz_NAME.cpp -> fuzz_NAME.
# Run them with tests/fuzz/run.sh (docs/reliability.md).
file(GLOB MEPNAV_FUZZ_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/fuzz_*.cpp)
foreach(src ${MEPNAV_FUZZ_SOURCES})
  get_filename_component(name ${src} NAME_WE)
  add_executable(${name} ${src} ${CMAKE_CURRENT_SOURCE_DIR}/fuzz_support.hpp)
  target_link_libraries(${name} PRIVATE mepnav::mepnav)
  target_link_options(${name} PRIVATE -fsanitize=fuzzer)
endforeach()
