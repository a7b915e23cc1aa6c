"""Shared helpers of the Python tests: tiny generated datasets and configurations, the mepnav tools."""
import math
import os
import subprocess
import sys
import tempfile
import unittest

import cv2
import numpy as np
import yaml

TOOLS = os.environ.get("MEPNAV_TOOLS_DIR", "")
PYTHON_DIR = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# A few hundred parameters (tests/nn_test_config.hpp's tiny network), 12 x 16 images, horizon 4.
TINY_NETWORK = {"image_rows": 12, "image_cols": 16, "conv_channels": [3, 4], "conv_kernels": [3, 3],
                "conv_strides": [2, 1], "image_fc": 8, "image_embedding": 6, "init_hidden": 6,
                "action_hidden": 5, "action_embedding": 4, "lstm_hidden": 3, "head_hidden": [5, 4]}
# src/sim/experiment.cpp apply_quick_config
QUICK_NETWORK = {"image_rows": 48, "image_cols": 64, "conv_channels": [8, 16, 16], "conv_kernels": [5, 3, 3],
                 "conv_strides": [2, 2, 2], "image_fc": 64, "image_embedding": 32, "init_hidden": 32,
                 "action_hidden": 16, "action_embedding": 16, "lstm_hidden": 32, "head_hidden": [32, 16]}


def tool(name):
    path = os.path.join(TOOLS, name)
    if not TOOLS or not os.path.exists(path):
        raise unittest.SkipTest(f"{name} not found (set MEPNAV_TOOLS_DIR to the build directory)")
    return path


def run(cmd, env=None, check=True):
    e = dict(os.environ)
    e["PYTHONPATH"] = PYTHON_DIR + os.pathsep + e.get("PYTHONPATH", "")
    e.setdefault("OMP_NUM_THREADS", "1")
    e.update(env or {})
    out = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, env=e)
    if check and out.returncode != 0:
        raise AssertionError(f"{' '.join(map(str, cmd))} failed ({out.returncode}):\n{out.stderr}")
    return out


class Completed:
    def __init__(self, returncode, stdout, stderr):
        self.returncode, self.stdout, self.stderr = returncode, stdout, stderr


def train(args, check=True):
    """python -m mepnav_torch.train ARGS in this process (saves a torch import per run)."""
    import contextlib
    import io
    from mepnav_torch import train as trainer
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = trainer.main([str(a) for a in args])
    if check and rc != 0:
        raise AssertionError(f"mepnav_torch.train {' '.join(map(str, args))} failed ({rc}):\n{err.getvalue()}")
    return Completed(rc, out.getvalue(), err.getvalue())


def write_config(path, network=None, horizon=4, history_frames=2, train=None):
    doc = {"label": {"horizon": horizon, "history_frames": history_frames},
           "planner": {"samples": 16},
           "network": dict(network or {}), "train": dict(train or {})}
    with open(path, "w") as f:
        yaml.safe_dump(doc, f)
    return path


def write_dataset(directory, runs=2, samples_per_run=40, rows=24, cols=32, horizon=4, history_frames=2,
                  spacing=2, seed=0, deviations=False):
    """labels.csv + PNGs in mepnav-label's format. Frames: grey noise with a coloured square whose colour
    sets a hazard; tau = hazard * mean(v) / 0.8 + 0.2 |mean(omega)|. With deviations, e_1..e_H columns
    rising to tau (tau = max_j e_j exactly, SPEC-SHARED S1)."""
    rng = np.random.default_rng(seed)
    os.makedirs(os.path.join(directory, "images"), exist_ok=True)
    header = ["run", "segment", "t", "tau", "x0", "y0", "yaw0"]
    header += [f"{n}_{k}" for k in range(horizon) for n in ("v", "omega")]
    if deviations:
        header += [f"e_{j}" for j in range(1, horizon + 1)]
    header += [f"image_{f}" for f in range(history_frames)]
    lines = [",".join(header)]
    for r in range(runs):
        n_frames = samples_per_run + spacing * (history_frames - 1)
        hazards, names = [], []
        for k in range(n_frames):
            img = rng.integers(90, 140, size=(rows, cols, 3), dtype=np.uint8)
            kind = rng.integers(0, 3)
            side = max(2, int(rows / 2.5))
            y, x = rng.integers(0, rows - side), rng.integers(0, cols - side)
            if kind == 1:
                img[y:y + side, x:x + side] = (255, 0, 0)  # BGR blue
            elif kind == 2:
                img[y:y + side, x:x + side] = (0, 0, 255)  # red
            hazards.append((0.1, 0.5, 1.0)[kind])
            name = f"images/run_{r}_frame_{k:04d}.png"
            cv2.imwrite(os.path.join(directory, name), img)
            names.append(name)
        for s in range(samples_per_run):
            k = s + spacing * (history_frames - 1)
            level, turn = rng.uniform(0, 0.8), rng.uniform(-1, 1)
            v = np.clip(level + rng.uniform(-0.1, 0.1, horizon), 0, 0.8)
            w = np.clip(turn + rng.uniform(-0.2, 0.2, horizon), -1, 1)
            tau = hazards[k] * v.mean() / 0.8 + 0.2 * abs(w.mean())
            row = [f"run_{r}", "0", repr(round(0.1 * s, 10)), repr(float(tau)), "0", "0", "0"]
            row += [repr(float(x)) for pair in zip(v, w) for x in pair]
            if deviations:
                e = [float(tau) * (j + 1) / horizon for j in range(horizon)]
                e[-1] = float(tau)
                row += [repr(x) for x in e]
            row += [names[k - f * spacing] for f in range(history_frames)]
            lines.append(",".join(row))
    with open(os.path.join(directory, "labels.csv"), "w") as f:
        f.write("\n".join(lines) + "\n")
    return directory


def write_actions(path, actions):
    n, horizon, _ = actions.shape
    with open(path, "w") as f:
        f.write(",".join(f"v_{t},omega_{t}" for t in range(horizon)) + "\n")
        for row in actions.reshape(n, -1):
            f.write(",".join(repr(float(x)) for x in row) + "\n")


def random_actions(n, horizon, seed=0):
    rng = np.random.default_rng(seed)
    return np.stack([rng.uniform(0, 0.8, (n, horizon)), rng.uniform(-1, 1, (n, horizon))], 2).astype(np.float32)


def max_relative_error(ours, theirs):
    ours, theirs = np.asarray(ours, np.float64), np.asarray(theirs, np.float64)
    return float(np.max(np.abs(ours - theirs)) / max(np.max(np.abs(theirs)), 1e-12))


class TempDirTest(unittest.TestCase):
    def setUp(self):
        self._tmp = tempfile.TemporaryDirectory(prefix="mepnav-torch-test-")
        self.tmp = self._tmp.name

    def tearDown(self):
        self._tmp.cleanup()

    def path(self, *parts):
        return os.path.join(self.tmp, *parts)
