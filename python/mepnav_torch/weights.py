"""Weights files both ways: mepnav's safetensors (docs/network.md, "Weights file") <-> state_dict.

safetensors: 8-byte little-endian header length N, N bytes of JSON (tensor name -> dtype, shape,
data_offsets; "__metadata__" -> strings), then the raw little-endian data. Written here (Debian has no
python3-safetensors) exactly as mepnav writes it: F32, tensors in name order, header padded with spaces
to a multiple of 8, mepnav's __metadata__; written to a temporary file and renamed.
"""
import json
import os
import struct
import tempfile

import numpy as np
import torch

from .config import MepnavConfig
from .errors import MepnavError

FORMAT = "mepnav.model_error_net"


def format_number(v):
    """Shortest round-trip text, as mepnav's io::format_double (std::to_chars): 1.0 -> '1'."""
    text = repr(float(v))
    return text[:-2] if text.endswith(".0") else text


def weights_metadata(config: MepnavConfig):
    return {"format": FORMAT, "format_version": "1", "network": config.network.to_json(),
            "output": config.network.output, "horizon": str(config.horizon),
            "history_frames": str(config.history_frames), "v_max": format_number(config.v_max),
            "omega_max": format_number(config.omega_max)}


def write_safetensors(path, tensors, metadata=None):
    """tensors: name -> torch.Tensor or np.ndarray (stored as F32)."""
    header, blobs, offset = {}, [], 0
    if metadata is not None:
        header["__metadata__"] = {k: str(v) for k, v in metadata.items()}
    for name in sorted(tensors):
        t = tensors[name]
        a = t.detach().cpu().to(torch.float32).numpy() if isinstance(t, torch.Tensor) else np.asarray(t, np.float32)
        data = np.ascontiguousarray(a).astype("<f4").tobytes()
        header[name] = {"dtype": "F32", "shape": list(a.shape), "data_offsets": [offset, offset + len(data)]}
        blobs.append(data)
        offset += len(data)
    head = json.dumps(header, separators=(",", ":")).encode()
    head += b" " * ((8 - len(head) % 8) % 8)
    directory = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", dir=directory)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(struct.pack("<Q", len(head)) + head)
            for b in blobs:
                f.write(b)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def read_safetensors(path):
    """Returns (tensors name -> np.float32 array, metadata dict). Every problem is one MepnavError."""
    try:
        with open(path, "rb") as f:
            raw = f.read()
    except OSError as e:
        raise MepnavError(f"cannot read: {e.strerror}", path) from None
    if len(raw) < 8:
        raise MepnavError("not a safetensors file: shorter than 8 bytes", path)
    (n,) = struct.unpack("<Q", raw[:8])
    if n > len(raw) - 8:
        raise MepnavError(f"not a safetensors file: header length {n} is past the end of the file", path)
    try:
        header = json.loads(raw[8:8 + n].decode())
    except (UnicodeDecodeError, json.JSONDecodeError):
        raise MepnavError("not a safetensors file: the header is not JSON", path) from None
    if not isinstance(header, dict):
        raise MepnavError("not a safetensors file: the header is not a JSON object", path)
    data = memoryview(raw)[8 + n:]
    metadata = header.pop("__metadata__", {}) or {}
    tensors = {}
    for name, info in header.items():
        if not isinstance(info, dict) or info.get("dtype") != "F32":
            raise MepnavError(f"dtype {info.get('dtype') if isinstance(info, dict) else info!r} is not F32", path,
                              field=name)
        shape, (begin, end) = info.get("shape"), info.get("data_offsets", (0, -1))
        count = int(np.prod(shape)) if shape else 1
        if not (0 <= begin <= end <= len(data)) or end - begin != 4 * count:
            raise MepnavError(f"data_offsets [{begin}, {end}] do not fit shape {shape} or the file", path, field=name)
        tensors[name] = np.frombuffer(data[begin:end], dtype="<f4").reshape(shape).astype(np.float32)
    return tensors, metadata


def check_metadata(config: MepnavConfig, path, metadata):
    """mepnav's check: a mepnav-written file must match horizon, history, scales and every network option."""
    if metadata.get("format") != FORMAT:
        return  # e.g. written by safetensors.torch.save_file: shapes decide
    def get(key):
        if key not in metadata:
            raise MepnavError("missing in a mepnav weights file", path, field=f"__metadata__.{key}")
        return metadata[key]

    def number(key):
        try:
            return float(get(key))
        except ValueError:
            raise MepnavError(f"is not a number: '{get(key)}'", path, field=f"__metadata__.{key}") from None
    for key, want, name in (("horizon", config.horizon, "label.horizon"),
                            ("history_frames", config.history_frames, "label.history_frames")):
        if number(key) != want:
            raise MepnavError(f"the weights were trained with {key} {get(key)} but {name} is {want}", path,
                              field=f"__metadata__.{key}")
    for key, want, name in (("v_max", config.v_max, "model.v_max"), ("omega_max", config.omega_max, "model.omega_max")):
        if abs(number(key) - want) > 1e-9 * max(1.0, abs(want)):
            raise MepnavError(f"the weights were trained with {key} {get(key)} but {name} is {format_number(want)} "
                              "(actions are divided by it inside the network)", path, field=f"__metadata__.{key}")
    try:
        stored = json.loads(get("network"))
    except json.JSONDecodeError:
        stored = None
    if not isinstance(stored, dict):
        raise MepnavError("is not a JSON object", path, field="__metadata__.network")
    stored.setdefault("output", metadata.get("output", "paper"))  # files from before network.output
    want = json.loads(config.network.to_json())
    for key, value in want.items():
        if stored.get(key) != value:
            raise MepnavError(f"the weights were trained with network.{key} = {json.dumps(stored.get(key))} but the "
                              f"configuration has {json.dumps(value)}", path, field="__metadata__.network")


def _hint(name, model):
    cfg = model.config
    if name == "head1.weight":
        if model.per_step:
            return f" (network.output per_step: its second dimension is network.lstm_hidden = {cfg.network.lstm_hidden})"
        return (f" (its second dimension is label.horizon x network.lstm_hidden = {cfg.horizon} x "
                f"{cfg.network.lstm_hidden})")
    if name == "conv1.weight":
        return f" (its second dimension is 3 x label.history_frames = {3 * cfg.history_frames})"
    if name == "fc1.weight":
        return (f" (its second dimension is the flattened output of the last convolution for a "
                f"{cfg.network.image_rows} x {cfg.network.image_cols} image)")
    return ""


def load_weights(model, path):
    """Loads a mepnav- or PyTorch-written safetensors file into model (the network of model.config).
    Missing, unexpected or misshapen tensors and metadata that disagrees with the configuration are one
    MepnavError naming the file and the tensor or key. Returns the file's __metadata__."""
    tensors, metadata = read_safetensors(path)
    check_metadata(model.config, path, metadata)
    state = model.state_dict()
    for name, p in state.items():
        if name not in tensors:
            raise MepnavError(f"missing tensor (the configured network needs shape {list(p.shape)})", path, field=name)
        if list(tensors[name].shape) != list(p.shape):
            raise MepnavError(f"shape {list(tensors[name].shape)} but the configured network needs {list(p.shape)}"
                              + _hint(name, model), path, field=name)
    for name in tensors:
        if name not in state:
            raise MepnavError("unexpected tensor (not a parameter of the configured network)", path, field=name)
    model.load_state_dict({k: torch.from_numpy(v.copy()) for k, v in tensors.items()})
    return metadata


def save_weights(model, path, extra_metadata=None):
    """Writes model's parameters with mepnav's __metadata__ (mepnav-plan --weights takes the file)."""
    metadata = weights_metadata(model.config)
    metadata.update(extra_metadata or {})
    write_safetensors(path, model.state_dict(), metadata)
