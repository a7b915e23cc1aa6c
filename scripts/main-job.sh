#!/usr/bin/env bash
# The README's main job: the quick version of the paper's experiments in the simulator
# (docs/experiment.md): pretraining in the tree world, grassland exploring and on-policy iterations
# (a Table-I-like table per iteration), the five-waypoint course with a retraining and a second
# attempt, and the goal-only and geometric baselines. Writes out/experiment/report.md.
# Then the evaluation protocol in small: the learned planner as an ensemble of seven quick trainings
# (training seeds 0-6) against the baselines and the oracle on course seeds 0-2. Writes
# out/evaluation/evaluation.md. Training seed 0 is the quick experiment's own training (--trained:
# the same weights, bit for bit), so six run, three on each core. Seven, not the protocol's nine, to
# keep the job near ten minutes (nine need eight new trainings, four rounds of two: 719 s in all);
# over 240 attempts seven and nine are the same within the noise (docs/results.md, "Session 28
# (second rule)"), and on the validation seeds seven touched shrubs slightly more, so the protocol
# stays at nine.
# It also labels the example run the repo ships (examples/data/example_run) into out/example-dataset.
#   bash scripts/main-job.sh BUILD_DIR
set -euo pipefail
if [ $# -ne 1 ]; then
  echo "usage: $0 BUILD_DIR" >&2
  exit 2
fi
build_dir=$(cd "$1" && pwd)
repo=$(cd "$(dirname "$0")/.." && pwd)
cd "$repo"
"$build_dir/mepnav-label" --log examples/data/example_run --out out/example-dataset \
  --trajectories out/example-dataset/trajectories.csv > /dev/null
echo "main-job: labeled the example run into out/example-dataset (summary.json)" >&2
start=$(date +%s)
"$build_dir/mepnav-sim" experiment --quick --out out/experiment --worlds worlds
end=$(date +%s)
echo "main-job: quick experiment finished in $((end - start)) s" >&2
echo "main-job: report: $repo/out/experiment/report.md (results: out/experiment/results.json)" >&2
start=$(date +%s)
"$build_dir/mepnav-sim" evaluate --world worlds/grassland.yaml --quick --train-seeds 0-6 --ensemble 7 --seeds 0-2 \
  --trained out/experiment --out out/evaluation --worlds worlds > /dev/null
end=$(date +%s)
echo "main-job: evaluation (ensemble of 7 quick trainings, 6 of them new, course seeds 0-2) finished in $((end - start)) s" >&2
# One line per arm: successes of attempts (docs/experiment.md, "The figures").
sed -n 's/^| \([a-z-]*\) | \([0-9]*\) | \([0-9]*\/[0-9]*\) \(\[[^]]*\]\) | \([0-9.]*\).*/main-job: \1: \3 courses completed \4, \5 collisions per attempt/p' \
  out/evaluation/evaluation.md | head -4 >&2
echo "main-job: evaluation: $repo/out/evaluation/evaluation.md" >&2
