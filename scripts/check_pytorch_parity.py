#!/usr/bin/env python3
"""PyTorch <-> mepnav parity check (not part of ctest: needs Debian's python3-torch).

Builds the PyTorch module listed in docs/network.md (pasted from the doc at run time, so the doc
itself is what is checked), initialises it randomly, writes its state_dict as a safetensors file the
way safetensors.torch.save_file does (no __metadata__), writes two random 96 x 128 images as PPM,
and compares torch's forward with `mepnav-predict` on random action sequences.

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


def main():
    build = pathlib.Path(sys.argv[1]).resolve()
    repo = pathlib.Path(__file__).resolve().parent.parent
    torch.manual_seed(0)
    model = module_from_doc(repo)().eval()
    with torch.no_grad():  # PyTorch's default init leaves tiny outputs; widen so differences would show
        for p in model.parameters():
            p.mul_(1.5)
    tmp = pathlib.Path(tempfile.mkdtemp(prefix="mepnav-parity-"))
    save_safetensors(model.state_dict(), tmp / "torch.safetensors")
    frames = [torch.randint(0, 256, (96, 128, 3), dtype=torch.uint8) for _ in range(2)]
    for i, f in enumerate(frames):
        write_ppm(tmp / f"frame{i}.ppm", f)
    n, horizon = 16, 20
    actions = torch.stack([torch.rand(n, horizon) * 0.8, torch.rand(n, horizon) * 2 - 1], dim=2)
    with open(tmp / "actions.csv", "w") as f:
        f.write(",".join(f"v_{t},omega_{t}" for t in range(horizon)) + "\n")
        for row in actions:
            f.write(",".join(repr(float(x)) for x in row.reshape(-1)) + "\n")
    out = subprocess.run([str(build / "mepnav-predict"), "--weights", str(tmp / "torch.safetensors"),
                          "--images", str(tmp / "frame0.ppm"), str(tmp / "frame1.ppm"),
                          "--actions", str(tmp / "actions.csv")], capture_output=True, text=True)
    if out.returncode != 0:
        sys.exit("mepnav-predict failed: " + out.stderr.strip())
    ours = torch.tensor([float(x) for x in out.stdout.split()])
    # Preprocessing of docs/network.md: RGB planes, x / 127.5 - 1, current frame first.
    images = torch.cat([f.permute(2, 0, 1).float() / 127.5 - 1 for f in frames], 0).unsqueeze(0).expand(n, -1, -1, -1)
    with torch.no_grad():
        theirs = model(images, actions)
    diff = (ours - theirs).abs().max().item()
    scale = theirs.abs().max().item()
    print(f"torch {torch.__version__}: max |mepnav - torch| = {diff:.3g} over {n} sequences "
          f"(|tau~| up to {scale:.3g}, spread {theirs.std().item():.3g})")
    sys.exit(0 if diff <= 1e-4 * max(1.0, scale) else 1)


if __name__ == "__main__":
    main()
