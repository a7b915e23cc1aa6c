"""The PyTorch twin of mepnav-predict: one tau~ per action sequence, same arguments, same output.

    python3 -m mepnav_torch.predict --weights W --images CURRENT PREVIOUS --actions A.csv [--config mepnav.yaml]
"""
import argparse
import csv
import sys

import numpy as np
import torch

from .config import load_config
from .data import frames_to_input, preprocess_frame
from .errors import MepnavError
from .model import ModelErrorNet
from .weights import load_weights


def read_action_sequences(path, horizon):
    """A.csv: header v_0,omega_0,...,v_{H-1},omega_{H-1}; columns by name. Returns float32 (N, H, 2)."""
    with open(path, newline="") as f:
        table = list(csv.reader(f))
    if not table:
        raise MepnavError("empty file", path)
    col = {h.strip(): i for i, h in enumerate(table[0])}
    if f"v_{horizon}" in col:
        raise MepnavError(f"column v_{horizon}: the sequences are longer than the network's horizon {horizon}", path, 1)
    cols = []
    for t in range(horizon):
        for name in (f"v_{t}", f"omega_{t}"):
            if name not in col:
                raise MepnavError("missing column", path, 1, field=name)
            cols.append(col[name])
    out = np.zeros((len(table) - 1, horizon * 2), np.float32)
    for r, row in enumerate(table[1:]):
        for k, c in enumerate(cols):
            try:
                out[r, k] = float(row[c])
            except (ValueError, IndexError):
                raise MepnavError("expected a number", path, r + 2, c + 1, table[0][c]) from None
    return out.reshape(-1, horizon, 2)


def predict(model, image_paths, actions):
    """tau~ (N,) for one image history (current first) and N raw action sequences (N, H, 2)."""
    import cv2
    cfg = model.config
    frames = []
    for p in image_paths:
        bgr = cv2.imread(p, cv2.IMREAD_COLOR)
        if bgr is None:
            raise MepnavError("cannot read image (missing or not decodable)", p)
        frames.append(preprocess_frame(bgr, cfg.network.image_rows, cfg.network.image_cols))
    images = torch.from_numpy(frames_to_input(frames)).unsqueeze(0).expand(len(actions), -1, -1, -1)
    with torch.no_grad():
        return model(images, torch.as_tensor(actions))


def main(argv=None):
    p = argparse.ArgumentParser(prog="python3 -m mepnav_torch.predict")
    p.add_argument("--weights", required=True)
    p.add_argument("--images", nargs="+", required=True)
    p.add_argument("--actions", required=True)
    p.add_argument("--config", default="")
    args = p.parse_args(argv)
    try:
        config = load_config(args.config)
        if len(args.images) != config.history_frames:
            raise MepnavError(f"--images: expected {config.history_frames} images (label.history_frames, current "
                              f"first), got {len(args.images)}")
        model = ModelErrorNet(config).eval()
        load_weights(model, args.weights)
        for tau in predict(model, args.images, read_action_sequences(args.actions, config.horizon)).tolist():
            print(f"{tau:.9g}")
    except MepnavError as e:
        print(f"mepnav_torch.predict: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
