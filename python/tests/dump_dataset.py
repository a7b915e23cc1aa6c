#!/usr/bin/env python3
"""For tests/test_python_dataset.cpp: loads DATASET_DIR with mepnav_torch's MepnavDataset and writes
what the C++ test compares with mepnav's Dataset::fill_batch and Dataset::split:
  OUT/images.f32 (N, C, rows, cols), OUT/actions.f32 (N, H, 2), OUT/tau.f32 (N) as raw little-endian
  float32, samples in file order; OUT/split.json {"train": [...], "validation": [...]} (train: settings).
    dump_dataset.py DATASET_DIR CONFIG OUT      (exit 77 when torch, numpy, cv2 or yaml is missing)"""
import json
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
try:
    import numpy as np
    import torch  # noqa: F401
    import cv2  # noqa: F401
    import yaml  # noqa: F401
except ImportError as e:
    print(f"SKIP: {e}")
    sys.exit(77)
from mepnav_torch.config import load_config
from mepnav_torch.data import MepnavDataset

data_dir, config_path, out = sys.argv[1:4]
config = load_config(config_path)
data = MepnavDataset([data_dir], config)
images, actions, tau, _ = data.batch(range(len(data)))
os.makedirs(out, exist_ok=True)
for name, t in (("images", images), ("actions", actions), ("tau", tau)):
    t.numpy().astype("<f4").tofile(os.path.join(out, f"{name}.f32"))
train, validation = data.split()
with open(os.path.join(out, "split.json"), "w") as f:
    json.dump({"train": train, "validation": validation}, f)
