#!/usr/bin/env bash
# Builds the libFuzzer targets in build-fuzz/ (clang, -DMEPNAV_FUZZ=ON), writes the seed corpora and
# runs each target for SECONDS (default 300) with its dictionary, -max_len and -rss_limit_mb.
# Findings land in build-fuzz/findings/<target>/ (crash-*, timeout-*, oom-*); the grown corpora in
# build-fuzz/corpus/<target>/. docs/reliability.md says what ran clean for how long.
#   tests/fuzz/run.sh [SECONDS] [TARGET...]     e.g. tests/fuzz/run.sh 3600 world safetensors
set -euo pipefail
cd "$(dirname "$0")/../.."
SECONDS_PER_TARGET=${1:-300}
shift || true
TARGETS=("$@")
[ ${#TARGETS[@]} -gt 0 ] || TARGETS=(run_log labels config world safetensors actions bag)
BUILD=${MEPNAV_FUZZ_BUILD:-build-fuzz}
launcher=()
command -v ccache >/dev/null && launcher=(-DCMAKE_CXX_COMPILER_LAUNCHER=ccache)
cmake -S . -B "$BUILD" -DCMAKE_BUILD_TYPE=Release -DCMAKE_CXX_COMPILER=clang++ -DMEPNAV_FUZZ=ON \
  -DMEPNAV_BUILD_TESTS=OFF -DMEPNAV_BUILD_BENCHMARKS=OFF -DMEPNAV_BUILD_TOOLS=OFF -DMEPNAV_INSTALL=OFF \
  "${launcher[@]}" >/dev/null
cmake --build "$BUILD" -j2 --target $(printf 'fuzz_%s ' "${TARGETS[@]}")
python3 tests/fuzz/make_corpus.py "$BUILD/seeds" >/dev/null
# Per target: dictionary, longest input, memory ceiling (MB). Inputs beyond the format's limits are
# rejected before allocating, so 2 GB (ASan's shadow included) is ample.
declare -A DICT=([run_log]=csv [labels]=csv [actions]=csv [config]=yaml [world]=yaml [safetensors]=safetensors [bag]=bag)
declare -A MAXLEN=([run_log]=16384 [labels]=16384 [actions]=4096 [config]=8192 [world]=16384 [safetensors]=65536 [bag]=65536)
status=0
for t in "${TARGETS[@]}"; do
  # fuzz_bag also starts from the rosbag2 fixtures of ../shared/data when present (read, not copied).
  EXTRA_SEEDS=()
  fixtures="$PWD/../shared/data/rosbag2-fixtures"
  [ "$t" = bag ] && [ -d "$fixtures" ] && EXTRA_SEEDS=("$fixtures/test_bag_mcap" "$fixtures/test_bag_sqlite3")
  mkdir -p "$BUILD/corpus/$t" "$BUILD/findings/$t"
  echo "== fuzz_$t for ${SECONDS_PER_TARGET} s"
  if ! (cd "$BUILD/findings/$t" && ASAN_OPTIONS=detect_leaks=1 "../../tests/fuzz/fuzz_$t" \
        -dict="$OLDPWD/tests/fuzz/${DICT[$t]}.dict" -max_len="${MAXLEN[$t]}" -rss_limit_mb=2048 -timeout=10 \
        -max_total_time="$SECONDS_PER_TARGET" -print_final_stats=1 \
        "../../corpus/$t" "../../seeds/$t" "${EXTRA_SEEDS[@]}" 2>&1 | tail -n 25); then
    status=1
  fi
done
exit $status
