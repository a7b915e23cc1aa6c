#!/usr/bin/env bash
# The sanitizer job (docs/reliability.md): builds the library, the tools and the test suite with
# AddressSanitizer, UndefinedBehaviorSanitizer and float-cast-overflow in a second build folder and
# runs ctest there. Any sanitizer finding fails the test it happens in: UBSan aborts (no recovery),
# ASan and LeakSanitizer exit with 86, distinct from the CLIs' 1, so a test that expects a CLI's
# error exit cannot mistake a finding for it.
#   scripts/sanitize.sh [BUILD_DIR] [SET]     SET: "parsers" (default) or "all"
# "parsers" is the reduced set CI runs: every test of a parser of outside data (CSV, run logs,
# labels.csv, configs, worlds, safetensors, images), the control loop (Navigator, MPPI, the network,
# the allocation counters) and the renderer; "all" is the whole suite. Extra ctest arguments: CTEST_ARGS.
set -euo pipefail
cd "$(dirname "$0")/.."
start=$(date +%s)
elapsed() { echo "$(( ($(date +%s) - start) / 60 )) min $(( ($(date +%s) - start) % 60 )) s"; }
BUILD=${1:-build-sanitize}
SET=${2:-parsers}
PARSER_TESTS=(test_reliability test_navigator_robustness test_csv test_run_log test_time_units test_twist_import
              test_bag_errors test_bag_formats test_config test_world test_safetensors test_dataset
              test_dataset_replace test_labeler test_label_cli test_navigator test_mppi test_planner_alloc
              test_model_error_net test_renderer test_image_input test_look_back)
SAN="-fsanitize=address,undefined,float-cast-overflow -fno-sanitize-recover=undefined,float-cast-overflow"
launcher=()
command -v ccache >/dev/null && launcher=(-DCMAKE_CXX_COMPILER_LAUNCHER=ccache)
# -O1 keeps the build and the instrumented run quick; NDEBUG as in the Release build the README tests.
cmake -S . -B "$BUILD" -DCMAKE_BUILD_TYPE=Release -DCMAKE_CXX_FLAGS_RELEASE="-O1 -g1 -DNDEBUG" \
  -DCMAKE_CXX_FLAGS="$SAN -fno-omit-frame-pointer" -DCMAKE_EXE_LINKER_FLAGS="$SAN" \
  -DCMAKE_SHARED_LINKER_FLAGS="$SAN" -DMEPNAV_BUILD_BENCHMARKS=OFF "${launcher[@]}"
export ASAN_OPTIONS="exitcode=86:detect_leaks=1:check_initialization_order=1:strict_init_order=1"
export LSAN_OPTIONS="exitcode=86:suppressions=$PWD/scripts/lsan.supp:print_suppressions=0"
# UBSan shares the exit code: combined with ASan, common flags may come from either variable.
export UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1:exitcode=86"
if [ "$SET" = all ]; then
  cmake --build "$BUILD" -j2
  echo "sanitizer job: built in $(elapsed)"
  # shellcheck disable=SC2086
  ctest --test-dir "$BUILD" --output-on-failure -j2 ${CTEST_ARGS:-}
  echo "sanitizer job: whole suite clean, $(elapsed) in all"
else
  # Only these executables (each also builds the tools it runs), run directly in the folder ctest
  # would use; a failure or a finding in any of them fails the job.
  cmake --build "$BUILD" -j2 --target "${PARSER_TESTS[@]}"
  echo "sanitizer job: built in $(elapsed)"
  failed=()
  for t in "${PARSER_TESTS[@]}"; do
    echo "== $t"
    if ! (cd "$BUILD/tests" && "./$t" --gtest_brief=1); then failed+=("$t"); fi
  done
  if ((${#failed[@]})); then
    echo "sanitizer job: failed: ${failed[*]}" >&2
    exit 1
  fi
  echo "sanitizer job: ${#PARSER_TESTS[@]} test executables clean, $(elapsed) in all"
fi
