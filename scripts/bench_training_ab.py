#!/usr/bin/env python3
"""Before/after comparison of bench_training in the same conditions (issue 15, session 14).

Alternates single-repetition runs of BM_TrainingEpoch/1 and /2 of two builds (the order flips every
run, so that a drift of the shared host hits both), then prints and stores the medians and the
two-thread / one-thread ratios. "pinned": the one-thread runs on CPU 1 and the two-thread runs on
CPUs 0,1 (scripts/bench_vs_pytorch.py's protocol, which gave session 13's 1.68x); "unpinned": both on
CPUs 0,1 (a one-thread run's background writer then has the other core).

    python3 scripts/bench_training_ab.py BASE_BUILD NEW_BUILD [--reps 7] [--mode pinned] [--json OUT]

BASE_BUILD / NEW_BUILD: Release build folders with tests/benchmarks/bench_training. The JSON holds
every run's Google Benchmark JSON output.
"""
import argparse
import json
import statistics
import subprocess
import time

ap = argparse.ArgumentParser()
ap.add_argument("base")
ap.add_argument("new")
ap.add_argument("--reps", type=int, default=7)
ap.add_argument("--mode", choices=["pinned", "unpinned"], default="pinned")
ap.add_argument("--json")
args = ap.parse_args()
builds = {"base": f"{args.base}/tests/benchmarks/bench_training", "new": f"{args.new}/tests/benchmarks/bench_training"}
cpus = {1: "1", 2: "0,1"} if args.mode == "pinned" else {1: "0,1", 2: "0,1"}
runs = []
for r in range(args.reps):
    for t in (1, 2):
        for b in (["base", "new"] if (r + t) % 2 == 0 else ["new", "base"]):
            load = open("/proc/loadavg").read().split()[:3]
            out = subprocess.run(["taskset", "-c", cpus[t], builds[b], f"--benchmark_filter=^BM_TrainingEpoch/{t}/",
                                  "--benchmark_format=json"], capture_output=True, text=True, check=True).stdout
            j = json.loads(out)
            v = j["benchmarks"][0]["items_per_second"]
            runs.append({"rep": r, "threads": t, "build": b, "cpus": cpus[t], "loadavg_before": load,
                         "utc": time.strftime("%H:%M:%S", time.gmtime()), "items_per_second": v, "google_benchmark": j})
            print(f"{runs[-1]['utc']} rep {r} threads {t} {b:4s} {v:7.1f} samples/s, load {' '.join(load)}", flush=True)
summary = {}
for b in builds:
    sel = lambda t: [x for x in runs if x["build"] == b and x["threads"] == t]
    med = {t: statistics.median(x["items_per_second"] for x in sel(t)) for t in (1, 2)}
    cpu = {t: statistics.median(x["google_benchmark"]["benchmarks"][0]["cpu_time"] for x in sel(t)) for t in (1, 2)}
    summary[b] = {"median_samples_per_s_1_thread": med[1], "median_samples_per_s_2_threads": med[2],
                  "ratio_2_over_1": med[2] / med[1],
                  "median_calling_thread_cpu_s_per_iteration_1_thread": cpu[1],
                  "median_calling_thread_cpu_s_per_iteration_2_threads": cpu[2]}
print(json.dumps(summary, indent=1))
if args.json:
    with open(args.json, "w") as f:
        json.dump({"mode": args.mode, "cpus": cpus, "reps": args.reps, "builds": builds, "summary": summary,
                   "runs": runs}, f, indent=1)
