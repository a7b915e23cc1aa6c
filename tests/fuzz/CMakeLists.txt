# One libFuzzer executable per parser of outside data: tests/fuzz/fuzz_NAME.cpp -> fuzz_NAME.
# Run them with tests/fuzz/run.sh (docs/reliability.md).
file(GLOB MEPNAV_FUZZ_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/fuzz_*.cpp)
foreach(src ${MEPNAV_FUZZ_SOURCES})
  get_filename_component(name ${src} NAME_WE)
  add_executable(${name} ${src} ${CMAKE_CURRENT_SOURCE_DIR}/fuzz_support.hpp)
  # Only the module the target parses (and what it depends on): a fuzz build then compiles only
  # what it fuzzes, and the first targets can run before the rest of the library is built.
  set(module mepnav::core)  # run logs, configs
  if(name STREQUAL "fuzz_labels")
    set(module mepnav::train)
  elseif(name STREQUAL "fuzz_bag")
    set(module mepnav::bag)
  elseif(name STREQUAL "fuzz_world")
    set(module mepnav::sim)
  elseif(name STREQUAL "fuzz_safetensors" OR name STREQUAL "fuzz_actions")
    set(module mepnav::nn)
  endif()
  target_link_libraries(${name} PRIVATE ${module})
  target_link_options(${name} PRIVATE -fsanitize=fuzzer)
endforeach()
