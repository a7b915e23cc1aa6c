#!/usr/bin/env bash
# The README's main job. For now: label the example run the repo ships
# (examples/data/example_run, written by scripts/make_example_run.cpp) into out/example-dataset and
# print the summary.
#   bash scripts/main-job.sh BUILD_DIR
set -euo pipefail
if [ $# -ne 1 ]; then
  echo "usage: $0 BUILD_DIR" >&2
  exit 2
fi
build_dir=$1
repo=$(cd "$(dirname "$0")/.." && pwd)
cd "$repo"
"$build_dir/mepnav-label" --log examples/data/example_run --out out/example-dataset \
  --trajectories out/example-dataset/trajectories.csv
echo "--- out/example-dataset/summary.json" >&2
cat out/example-dataset/summary.json
