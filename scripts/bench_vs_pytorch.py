#!/usr/bin/env python3
"""mepnav vs PyTorch, side by side in one run, on the same core (issue 15; not part of ctest).

Times, in PyTorch (Debian's python3-torch, CPU) and in mepnav's Google Benchmark targets:

  * the planning evaluation of the default network: the image branch once on one history
    (1 x 6 x 96 x 128) plus N = 128 action sequences sharing its (h0, c0), at H = 20 and H = 40
    (mepnav: bench_network's BM_PlanningEvaluationByOutput/128/H/0, the paper head; the per_step head,
    .../H/1, is measured in the same alternation and printed as its ratio to the paper head);
  * training at batch 32: samples per second of forward + MSE + backward + Adam (PyTorch: one
    optimiser step on a batch already in memory; mepnav: bench_training's BM_TrainingEpoch/T, a whole
    Trainer run of 3 epochs over 640 samples, which ALSO includes batch assembly, the per-epoch
    checkpoint, train_log.csv and the loss plot, so the comparison favours PyTorch; until session 13 it
    also re-ran the forward pass over all 640 samples after every epoch for the validation figures,
    as the trainer did when there was no validation split), with one thread and with two.

The PyTorch network is the listing of docs/network.md, pasted from the doc at run time (as
scripts/check_pytorch_parity.py does), so the doc is what is measured. Both sides run pinned with
taskset to the same CPU(s), one thread each (two for the two-thread rows), and the repetitions
alternate between PyTorch and mepnav, so that load from other processes on a shared machine hits both
alike; the printed figures are medians over the repetitions, and the ratios are what to quote
(absolute times drift with the machine's load).

    python3 scripts/bench_vs_pytorch.py BUILD_DIR [--reps 5] [--cpu 1] [--cpus2 0,1] [--json OUT]
        [--skip-training] [--baseline OTHER_BUILD_DIR]

--baseline also runs another build's benchmark binaries (e.g. of the commit before an optimisation)
in the same alternation, so that a before / after comparison sees the same load.

Needs BUILD_DIR/tests/benchmarks/bench_network and bench_training (Release build).
"""
import argparse
import json
import os
import pathlib
import re
import statistics
import subprocess
import sys
import time

REPO = pathlib.Path(__file__).resolve().parent.parent
N_SEQUENCES = 128
HORIZONS = (20, 40)
BATCH = 32


# ------------------------------------------------------------------------------------------------
# PyTorch side (runs in a child process started under taskset, see torch_measure()).

def module_from_doc():
    text = (REPO / "docs" / "network.md").read_text()
    code = re.search(r"## The same network in PyTorch\s+```python\n(.*?)```", text, re.S).group(1)
    namespace = {}
    exec(code, namespace)
    return namespace["ModelErrorNet"]


def planning_evaluation(model, image, actions):
    """The image branch once (image: 1 x C x rows x cols), then the N sequences of `actions`
    (N x H x 2) sharing its (h0, c0): the same work as mepnav's encode_image + predict_sequences,
    written with the listing's own layers in the listing's order."""
    import torch
    import torch.nn.functional as F
    x = image
    for i in range(model.n_conv):
        x = F.relu(getattr(model, f"conv{i + 1}")(x))
    x = torch.flatten(x, 1)
    x = model.fc2(F.relu(model.fc1(x)))
    hc = model.init2(F.relu(model.init1(x)))
    n = actions.shape[0]
    h0 = hc[:, : model.hidden].unsqueeze(0).expand(1, n, model.hidden).contiguous()
    c0 = hc[:, model.hidden:].unsqueeze(0).expand(1, n, model.hidden).contiguous()
    a = actions / actions.new_tensor(model.scale)
    a = model.act2(F.relu(model.act1(a)))
    out, _ = model.lstm(a, (h0, c0))
    z = out.reshape(n, -1)
    for i in range(model.n_head - 1):
        z = F.leaky_relu(getattr(model, f"head{i + 1}")(z), model.slope)
    return getattr(model, f"head{model.n_head}")(z).squeeze(1)


def torch_worker(what, threads, seconds):
    import torch
    torch.set_num_threads(threads)
    torch.manual_seed(0)
    Net = module_from_doc()
    result = {"torch": torch.__version__, "threads": torch.get_num_threads()}
    if what.startswith("plan"):
        horizon = int(what[4:])
        model = Net(horizon=horizon).eval()
        image = torch.rand(1, 6, 96, 128) * 2 - 1
        actions = torch.stack([torch.rand(N_SEQUENCES, horizon) * 0.8,
                               torch.rand(N_SEQUENCES, horizon) * 2 - 1], dim=2)
        with torch.no_grad():
            for _ in range(5):
                planning_evaluation(model, image, actions)
            # Mean over a timed window, the statistic Google Benchmark reports per repetition.
            calls, t0 = 0, time.perf_counter()
            while time.perf_counter() - t0 < seconds or calls < 10:
                planning_evaluation(model, image, actions)
                calls += 1
        result["ms"] = 1e3 * (time.perf_counter() - t0) / calls
    else:  # train
        model = Net().train()
        opt = torch.optim.Adam(model.parameters(), lr=1e-4)
        loss_fn = torch.nn.MSELoss()
        images = torch.rand(BATCH, 6, 96, 128) * 2 - 1
        actions = torch.stack([torch.rand(BATCH, 20) * 0.8, torch.rand(BATCH, 20) * 2 - 1], dim=2)
        tau = torch.rand(BATCH)

        def step():
            opt.zero_grad()
            loss = loss_fn(model(images, actions), tau)
            loss.backward()
            opt.step()

        for _ in range(2):
            step()
        steps, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < seconds or steps < 3:
            step()
            steps += 1
        result["samples_per_s"] = steps * BATCH / (time.perf_counter() - t0)
    print(json.dumps(result))


def torch_measure(cpus, what, threads, seconds):
    out = subprocess.run(["taskset", "-c", cpus, sys.executable, __file__, "--torch-worker", what,
                          "--threads", str(threads), "--seconds", str(seconds)],
                         capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


# ------------------------------------------------------------------------------------------------
# mepnav side: one repetition of a Google Benchmark target, JSON output.

def mepnav_measure(binary, cpus, name, min_time):
    """name: a regular expression matched from the start of the benchmark's name."""
    cmd = ["taskset", "-c", cpus, str(binary), f"--benchmark_filter=^{name}", "--benchmark_format=json",
           "--benchmark_repetitions=1"]
    if min_time:
        cmd.append(f"--benchmark_min_time={min_time}")
    out = subprocess.run(cmd, capture_output=True, text=True, check=True)
    report = json.loads(out.stdout)
    runs = [b for b in report["benchmarks"] if b.get("run_type", "iteration") == "iteration"]
    if not runs:
        sys.exit(f"{binary.name}: no benchmark matched {name}")
    return runs[0], report["context"]


def to_ms(b):
    scale = {"ns": 1e-6, "us": 1e-3, "ms": 1.0, "s": 1e3}[b["time_unit"]]
    return b["real_time"] * scale


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("build", nargs="?")
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--cpu", default="1", help="CPU for the one-thread runs (taskset -c)")
    ap.add_argument("--cpus2", default="0,1", help="CPUs for the two-thread runs")
    ap.add_argument("--json", help="also write all measurements here")
    ap.add_argument("--skip-training", action="store_true")
    ap.add_argument("--baseline", help="another build directory to measure in the same run")
    ap.add_argument("--torch-worker")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--seconds", type=float, default=1.0)
    args = ap.parse_args()
    if args.torch_worker:
        return torch_worker(args.torch_worker, args.threads, args.seconds)
    if not args.build:
        ap.error("BUILD_DIR is required")
    bench = pathlib.Path(args.build).resolve() / "tests" / "benchmarks"
    network, training = bench / "bench_network", bench / "bench_training"
    for b in (network, training):
        if not b.exists():
            sys.exit(f"missing {b}: build the bench_network and bench_training targets (Release)")

    rows = []  # (label, torch key, mepnav key, kind)
    for h in HORIZONS:
        rows.append((f"planning evaluation N={N_SEQUENCES} H={h}, 1 thread", ("plan%d" % h, 1, args.cpu),
                     (network, f"BM_PlanningEvaluationByOutput/{N_SEQUENCES}/{h}/0$", args.cpu, 0.5), "ms"))
    if not args.skip_training:
        rows.append(("training batch 32, 1 thread", ("train", 1, args.cpu),
                     (training, "BM_TrainingEpoch/1/", args.cpu, 0), "samples/s"))
        rows.append(("training batch 32, 2 threads", ("train", 2, args.cpus2),
                     (training, "BM_TrainingEpoch/2/", args.cpus2, 0), "samples/s"))
    results = {label: {"torch": [], "mepnav": [], "baseline": [], "per_step": [], "baseline_per_step": []}
               for label, *_ in rows}
    baseline = pathlib.Path(args.baseline).resolve() / "tests" / "benchmarks" if args.baseline else None
    context = None
    load_before = os.getloadavg()
    for rep in range(args.reps):
        for label, (what, threads, cpus), (binary, name, mcpus, min_time), kind in rows:
            t = torch_measure(cpus, what, threads, 1.0 if kind == "ms" else 5.0)
            m, context = mepnav_measure(binary, mcpus, name, min_time)
            value = (lambda b: to_ms(b)) if kind == "ms" else (lambda b: b["items_per_second"])
            results[label]["torch"].append(t["ms"] if kind == "ms" else t["samples_per_s"])
            results[label]["mepnav"].append(value(m))
            if baseline:
                results[label]["baseline"].append(value(mepnav_measure(baseline / binary.name, mcpus, name, min_time)[0]))
            if kind == "ms":  # the per_step head (network.output per_step) on the same evaluation
                ps = name.replace("/0$", "/1$")
                results[label]["per_step"].append(value(mepnav_measure(binary, mcpus, ps, min_time)[0]))
                if baseline:
                    results[label]["baseline_per_step"].append(
                        value(mepnav_measure(baseline / binary.name, mcpus, ps, min_time)[0]))
            torch_version = t["torch"]
        print(f"repetition {rep + 1}/{args.reps} done (load average {os.getloadavg()[0]:.2f})", file=sys.stderr)
    load_after = os.getloadavg()

    print(f"torch {torch_version}, mepnav {network.parent.parent.parent}; {args.reps} alternating repetitions, "
          f"medians; one-thread runs on CPU {args.cpu}, two-thread runs on CPUs {args.cpus2}")
    print(f"load average before / after: {load_before[0]:.2f} / {load_after[0]:.2f} "
          f"(a shared machine: quote the ratios)")
    if context:
        print(f"Google Benchmark context: {context.get('num_cpus')} CPUs at {context.get('mhz_per_cpu')} MHz, "
              f"library built as {context.get('library_build_type')}")
    summary = {}
    for label, _, _, kind in rows:
        t = statistics.median(results[label]["torch"])
        m = statistics.median(results[label]["mepnav"])
        if kind == "ms":
            ratio = m / t
            print(f"{label:45s} PyTorch {t:8.3f} ms   mepnav {m:8.3f} ms   mepnav / PyTorch time = {ratio:.3f}x")
        else:
            ratio = m / t
            print(f"{label:45s} PyTorch {t:8.1f} /s    mepnav {m:8.1f} /s    mepnav / PyTorch rate = {ratio:.2f}x")
        summary[label] = {"torch": t, "mepnav": m, "ratio": ratio, "all": results[label]}
        if baseline:
            bl = statistics.median(results[label]["baseline"])
            print(f"{'':45s} baseline {bl:8.3f}: baseline / PyTorch = {bl / t:.3f}x, this build / baseline = {m / bl:.3f}x")
            summary[label]["baseline"] = bl
        if results[label]["per_step"]:
            ratios = [a / b for a, b in zip(results[label]["per_step"], results[label]["mepnav"])]
            line = (f"{'':45s} per_step head {statistics.median(results[label]['per_step']):8.3f} ms: "
                    f"per_step / paper (median of per-repetition ratios) = {statistics.median(ratios):.3f}x")
            summary[label]["per_step"] = statistics.median(results[label]["per_step"])
            summary[label]["per_step_over_paper"] = statistics.median(ratios)
            if results[label]["baseline_per_step"]:
                bratios = [a / b for a, b in zip(results[label]["baseline_per_step"], results[label]["baseline"])]
                line += f", baseline {statistics.median(bratios):.3f}x"
                summary[label]["baseline_per_step_over_paper"] = statistics.median(bratios)
            print(line)
    one, two = "training batch 32, 1 thread", "training batch 32, 2 threads"
    if one in summary and two in summary:
        print(f"{'training, 2 threads / 1 thread':45s} PyTorch {summary[two]['torch'] / summary[one]['torch']:.2f}x"
              f"          mepnav {summary[two]['mepnav'] / summary[one]['mepnav']:.2f}x")
    if args.json:
        pathlib.Path(args.json).write_text(json.dumps({"load_before": load_before, "load_after": load_after,
                                                       "context": context, "results": summary}, indent=1))


if __name__ == "__main__":
    main()
