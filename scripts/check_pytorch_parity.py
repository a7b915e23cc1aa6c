#!/usr/bin/env python3
"""PyTorch <-> mepnav parity check (not part of ctest: needs Debian's python3-torch).

Builds the PyTorch module listed in docs/network.md (pasted from the doc at run time, so the doc
itself is what is checked), initialises it randomly, writes its state_dict as a safetensors file the
way safetensors.torch.save_file does (no __metadata__), writes two random 96 x 128 images as PPM,
and compares torch's forward with `mepnav-predict` on random action sequences, for both
network.output forms: paper (tau~) and per_step (every e~_t through `mepnav-predict --steps`, and
tau~ = max_t e~_t). Passes when every difference is at most 1e-5 of the largest |value|.

    python3 scripts/check_pytorch_parity.py BUILD_DIR
"""
import json
import os
import pathlib
import re
import struct
import subprocess
import sys
import tempfile

import torch


def module_from_doc(repo):
    text = (repo / "docs" / "network.md").read_text()
    code = re.search(r"## The same network in PyTorch\s+```python\n(.*?)```", text, re.S).group(1)
    namespace = {}
    exec(code, namespace)
    return namespace["ModelErrorNet"]


def save_safetensors(state, path):
    header, blobs, offset = {}, [], 0
    for name, tensor in state.items():
        data = tensor.detach().contiguous().to(torch.float32).numpy().tobytes()
        header[name] = {"dtype": "F32", "shape": list(tensor.shape), "data_offsets": [offset, offset + len(data)]}
        blobs.append(data)
        offset += len(data)
    head = json.dumps(header).encode()
    head += b" " * ((8 - len(head) % 8) % 8)
    with open(path, "wb") as f:
        f.write(struct.pack("<Q", len(head)) + head + b"".join(blobs))


def write_ppm(path, rgb):  # rgb: (rows, cols, 3) uint8 tensor
    rows, cols, _ = rgb.shape
    with open(path, "wb") as f:
        f.write(b"P6\n%d %d\n255\n" % (cols, rows) + rgb.numpy().tobytes())


def run_predict(build, tmp, config, extra):
    cmd = [str(build / "mepnav-predict"), "--weights", str(tmp / "torch.safetensors"),
           "--images", str(tmp / "frame0.ppm"), str(tmp / "frame1.ppm"),
           "--actions", str(tmp / "actions.csv"), "--config", str(config)] + extra
    out = subprocess.run(cmd, capture_output=True, text=True)
    if out.returncode != 0:
        sys.exit("mepnav-predict failed: " + out.stderr.strip())
    return torch.tensor([[float(x) for x in line.split(",")] for line in out.stdout.split()])


def check(build, repo, output):
    torch.manual_seed(0)
    model = module_from_doc(repo)(output=output).eval()
    with torch.no_grad():  # PyTorch's default init leaves tiny outputs; widen so differences would show
        for p in model.parameters():
            p.mul_(1.5)
    tmp = pathlib.Path(tempfile.mkdtemp(prefix="mepnav-parity-" + output + "-"))
    save_safetensors(model.state_dict(), tmp / "torch.safetensors")
    config = tmp / "mepnav.yaml"
    config.write_text(f"network:\n  output: {output}\n")
    frames = [torch.randint(0, 256, (96, 128, 3), dtype=torch.uint8) for _ in range(2)]
    for i, f in enumerate(frames):
        write_ppm(tmp / f"frame{i}.ppm", f)
    n, horizon = 16, 20
    actions = torch.stack([torch.rand(n, horizon) * 0.8, torch.rand(n, horizon) * 2 - 1], dim=2)
    with open(tmp / "actions.csv", "w") as f:
        f.write(",".join(f"v_{t},omega_{t}" for t in range(horizon)) + "\n")
        for row in actions:
            f.write(",".join(repr(float(x)) for x in row.reshape(-1)) + "\n")
    # Preprocessing of docs/network.md: RGB planes, x / 127.5 - 1, current frame first.
    images = torch.cat([f.permute(2, 0, 1).float() / 127.5 - 1 for f in frames], 0).unsqueeze(0).expand(n, -1, -1, -1)
    with torch.no_grad():
        theirs = model(images, actions)
    pairs = []  # (what, mepnav, torch)
    ours_tau = run_predict(build, tmp, config, []).reshape(-1)
    if output == "per_step":
        ours_steps = run_predict(build, tmp, config, ["--steps"])
        pairs.append(("e~_t", ours_steps, theirs))
        pairs.append(("tau~ = max_t e~_t", ours_tau, theirs.max(dim=1).values))
    else:
        pairs.append(("tau~", ours_tau, theirs))
    ok = True
    for what, ours, ref in pairs:
        diff = (ours - ref).abs().max().item()
        scale = ref.abs().max().item()
        rel = diff / max(scale, 1e-12)
        print(f"torch {torch.__version__}, network.output {output}, {what}: max |mepnav - torch| = {diff:.3g} "
              f"over {ref.numel()} values (|value| up to {scale:.3g}, spread {ref.std().item():.3g}; "
              f"relative to the largest {rel:.3g})")
        ok = ok and rel <= 1e-5
    return ok


def main():
    build = pathlib.Path(sys.argv[1]).resolve()
    repo = pathlib.Path(__file__).resolve().parent.parent
    ok = all([check(build, repo, output) for output in ("paper", "per_step")])
    sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main()
