find_package(GTest REQUIRED)
include(GoogleTest)

# Where tests look for ../shared/data (real recorded data and fixtures; tests skip when absent)
# and for files the repo ships (examples/data, worlds/).
set(MEPNAV_TEST_DEFINES
  MEPNAV_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
  MEPNAV_SHARED_DATA_DIR="${PROJECT_SOURCE_DIR}/../shared/data"
  MEPNAV_TOOLS_DIR="${PROJECT_BINARY_DIR}")

# One test file per header: tests/test_NAME.cpp becomes the executable test_NAME.
file(GLOB MEPNAV_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/test_*.cpp)
foreach(src ${MEPNAV_TEST_SOURCES})
  get_filename_component(name ${src} NAME_WE)
  if(name STREQUAL "test_onnx_export" AND NOT (TARGET mepnav_onnx AND TARGET opencv_dnn))
    continue()  # needs libonnx-dev (the exporter) and OpenCV's dnn module (the check)
  endif()
  add_executable(${name} ${src} ${CMAKE_CURRENT_SOURCE_DIR}/test_support.hpp)
  if(name STREQUAL "test_onnx_export")
    target_link_libraries(${name} PRIVATE mepnav::onnx opencv_dnn onnx onnx_proto)
  endif()
  target_link_libraries(${name} PRIVATE mepnav::mepnav GTest::gtest GTest::gtest_main)
  target_compile_definitions(${name} PRIVATE ${MEPNAV_TEST_DEFINES})
  target_include_directories(${name} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
  if(MEPNAV_BUILD_TOOLS AND MEPNAV_TOOLS)
    # Tests that run the CLIs need them built first.
    add_dependencies(${name} ${MEPNAV_TOOLS})
  endif()
  gtest_discover_tests(${name} WORKING_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR} DISCOVERY_TIMEOUT 60
    PROPERTIES TIMEOUT 600)
endforeach()

# The package test: install into the build tree, then configure and build examples/ against it
# with find_package(mepnav), the way a robot stack would.
if(MEPNAV_INSTALL)
  set(MEPNAV_TEST_PREFIX ${PROJECT_BINARY_DIR}/test-install)
  set(MEPNAV_EXAMPLES_BUILD ${PROJECT_BINARY_DIR}/examples-build)
  add_test(NAME package.install
    COMMAND ${CMAKE_COMMAND} --install ${PROJECT_BINARY_DIR} --prefix ${MEPNAV_TEST_PREFIX})
  set_tests_properties(package.install PROPERTIES FIXTURES_SETUP mepnav_installed)
  add_test(NAME package.examples_configure
    COMMAND ${CMAKE_COMMAND} -S ${PROJECT_SOURCE_DIR}/examples -B ${MEPNAV_EXAMPLES_BUILD}
      -DCMAKE_PREFIX_PATH=${MEPNAV_TEST_PREFIX} -DCMAKE_BUILD_TYPE=${CMAKE_BUILD_TYPE}
      # The same compiler and flags as this build: a sanitizer build's library needs its runtime
      # in the examples too (scripts/sanitize.sh).
      -DCMAKE_CXX_COMPILER=${CMAKE_CXX_COMPILER} "-DCMAKE_CXX_FLAGS=${CMAKE_CXX_FLAGS}"
      "-DCMAKE_EXE_LINKER_FLAGS=${CMAKE_EXE_LINKER_FLAGS}")
  set_tests_properties(package.examples_configure PROPERTIES
    FIXTURES_REQUIRED mepnav_installed FIXTURES_SETUP mepnav_examples_configured)
  add_test(NAME package.examples_build
    COMMAND ${CMAKE_COMMAND} --build ${MEPNAV_EXAMPLES_BUILD} --parallel 2)
  set_tests_properties(package.examples_build PROPERTIES
    FIXTURES_REQUIRED mepnav_examples_configured FIXTURES_SETUP mepnav_examples_built TIMEOUT 900)
  add_test(NAME package.examples_run
    COMMAND ${CMAKE_COMMAND} --build ${MEPNAV_EXAMPLES_BUILD} --target run_examples)
  set_tests_properties(package.examples_run PROPERTIES FIXTURES_REQUIRED mepnav_examples_built)
endif()

# The PyTorch side (python/mepnav_torch, docs/scaling.md). Debian's python3-torch lives in /usr/bin's
# python3, so that one is preferred; without torch the tests exit 77 and ctest reports them skipped
# (scripts/install-deps.sh --with-python installs it).
find_program(MEPNAV_PYTHON NAMES python3 PATHS /usr/bin NO_DEFAULT_PATH)
find_program(MEPNAV_PYTHON NAMES python3)
if(TARGET test_python_dataset)
  target_compile_definitions(test_python_dataset PRIVATE MEPNAV_PYTHON="${MEPNAV_PYTHON}")
endif()
if(MEPNAV_PYTHON AND MEPNAV_BUILD_TOOLS)
  function(mepnav_python_test name)
    add_test(NAME python.${name}
      COMMAND ${MEPNAV_PYTHON} ${PROJECT_SOURCE_DIR}/python/tests/run.py ${ARGN})
    set_tests_properties(python.${name} PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 600
      ENVIRONMENT "MEPNAV_TOOLS_DIR=${PROJECT_BINARY_DIR};OMP_NUM_THREADS=1")
  endfunction()
  mepnav_python_test(parity test_parity)
  mepnav_python_test(ddp test_ddp)
  mepnav_python_test(errors test_errors)
  mepnav_python_test(dataset test_dataset)
  mepnav_python_test(resume test_resume)
  mepnav_python_test(per_step test_per_step PerStep.test_head_per_step_and_tau_is_the_max
    PerStep.test_mepnav_export_takes_torch_per_step_weights PerStep.test_training_per_step_fits_the_deviations)
  # Skips until mepnav's config accepts network.output (SPEC-SHARED S2), then compares.
  mepnav_python_test(per_step_parity test_per_step PerStep.test_mepnav_predicts_the_same)
  # torchrun's two processes and the trainers share the machine's cores with the rest of the suite.
  set_tests_properties(python.ddp PROPERTIES PROCESSORS 2)
endif()
