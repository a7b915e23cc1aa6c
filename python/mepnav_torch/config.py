"""The parts of mepnav.yaml the PyTorch side needs (docs/configuration.md), with mepnav's defaults
(include/mepnav/config.hpp). mepnav itself validates the whole file; here every key of `network:` is
known (the model has every option), `train:`, `label:` and `model:` keys that only mepnav uses are
ignored, and other sections are not read."""
import dataclasses
import json
from dataclasses import dataclass, field
from typing import List

from .errors import MepnavError

OUTPUT_FORMS = ("paper", "per_step")


@dataclass
class NetworkOptions:
    image_rows: int = 96
    image_cols: int = 128
    conv_channels: List[int] = field(default_factory=lambda: [32, 64, 64])
    conv_kernels: List[int] = field(default_factory=lambda: [5, 3, 3])
    conv_strides: List[int] = field(default_factory=lambda: [2, 2, 2])
    image_fc: int = 256
    image_embedding: int = 128
    init_hidden: int = 128
    action_hidden: int = 16
    action_embedding: int = 16
    lstm_hidden: int = 64
    head_hidden: List[int] = field(default_factory=lambda: [64, 32])
    leaky_slope: float = 0.01
    # SPEC-SHARED S2: "paper" (one head over the H concatenated LSTM outputs) or "per_step"
    output: str = "paper"

    def to_json(self):
        """As mepnav's to_json(NetworkOptions): compact, keys sorted. `output` is always written (mepnav
        builds without network.output ignore keys they do not know)."""
        return json.dumps(dataclasses.asdict(self), sort_keys=True, separators=(",", ":"))


@dataclass
class TrainOptions:
    lr: float = 1e-4
    batch: int = 32
    epochs: int = 20
    patience: int = 3
    min_delta: float = 1e-4
    val_fraction: float = 0.1
    val_block: float = 10.0
    seed: int = 0


@dataclass
class MepnavConfig:
    network: NetworkOptions = field(default_factory=NetworkOptions)
    train: TrainOptions = field(default_factory=TrainOptions)
    horizon: int = 20          # label.horizon
    history_frames: int = 2    # label.history_frames
    v_max: float = 0.8         # model.v_max
    omega_max: float = 1.0     # model.omega_max


def _typed(value, default, where):
    if isinstance(default, bool):
        ok = isinstance(value, bool)
    elif isinstance(default, int):
        ok = isinstance(value, int) and not isinstance(value, bool)
    elif isinstance(default, float):
        ok = isinstance(value, (int, float)) and not isinstance(value, bool)
        value = float(value) if ok else value
    elif isinstance(default, str):
        ok = isinstance(value, str)
    else:  # list of ints
        ok = isinstance(value, list) and all(isinstance(v, int) and not isinstance(v, bool) for v in value)
    if not ok:
        raise MepnavError(f"expected {type(default).__name__}, got {value!r}", *where)
    return value


def config_from_dict(doc, name="<config>"):
    cfg = MepnavConfig()
    doc = doc or {}
    if not isinstance(doc, dict):
        raise MepnavError("expected a mapping of sections", name)
    net = doc.get("network") or {}
    known = {f.name: f for f in dataclasses.fields(NetworkOptions)}
    net = dict(net)
    # mepnav's path features (network.path_layers, docs/network.md) are not implemented here: an
    # empty list (the paper network, what mepnav writes by default) is accepted, any other refused.
    path_layers = net.pop("path_layers", [])
    heights = net.pop("path_heights", [])
    net.pop("path_offsets", None)  # read with path_layers, which must be [] here
    # mepnav's network.fc1_weights (float | bf16) is how mepnav's planner stores fc1's weights at
    # inference; the network, its training and its weights files are float either way, as here.
    fc1_weights = net.pop("fc1_weights", "float")
    if fc1_weights not in ("float", "bf16"):
        raise MepnavError(f"expected one of bf16, float, got {fc1_weights!r}", name, field="network.fc1_weights")
    if not isinstance(heights, list) or not all(isinstance(h, (int, float)) and not isinstance(h, bool) for h in heights):
        raise MepnavError(f"expected a list of numbers, got {heights!r}", name, field="network.path_heights")
    if path_layers != []:
        raise MepnavError("path features are mepnav's (C++ network) only; the PyTorch twin has none",
                          name, field="network.path_layers")
    for key, value in net.items():
        if key not in known:
            raise MepnavError("unknown key", name, field=f"network.{key}")
        setattr(cfg.network, key, _typed(value, getattr(cfg.network, key), (name, 0, 0, f"network.{key}")))
    if cfg.network.output not in OUTPUT_FORMS:
        raise MepnavError(f"expected one of {', '.join(OUTPUT_FORMS)}, got '{cfg.network.output}'", name,
                          field="network.output")
    n = cfg.network
    if not (len(n.conv_channels) == len(n.conv_kernels) == len(n.conv_strides)) or not n.conv_channels:
        raise MepnavError("conv_channels, conv_kernels and conv_strides need the same non-zero length", name,
                          field="network.conv_channels")
    tr = doc.get("train") or {}
    for key, value in tr.items():
        if hasattr(cfg.train, key):
            setattr(cfg.train, key, _typed(value, getattr(cfg.train, key), (name, 0, 0, f"train.{key}")))
    if tr.get("mirror") is True:
        # mepnav's train.mirror (docs/training.md) is not implemented here: say so instead of
        # training without it.
        raise MepnavError("mirror augmentation is mepnav's (C++ trainer) only; the PyTorch trainer has none",
                          name, field="train.mirror")
    rank_weight = tr.get("rank_weight", 0)
    if not isinstance(rank_weight, (int, float)) or isinstance(rank_weight, bool) or rank_weight != 0:
        # likewise mepnav's within-state ranking loss (docs/training.md, "Ranking loss")
        raise MepnavError("the within-state ranking loss is mepnav's (C++ trainer) only; the PyTorch trainer "
                          f"has none (train.rank_weight must be 0 here, got {rank_weight!r})", name,
                          field="train.rank_weight")
    state_group = tr.get("state_group", 0)
    if not isinstance(state_group, int) or isinstance(state_group, bool) or state_group != 0:
        # and mepnav's state groups (docs/training.md, "State groups"), which change the epoch's order
        raise MepnavError("state groups are mepnav's (C++ trainer) only; the PyTorch trainer shuffles samples "
                          f"plainly (train.state_group must be 0 here, got {state_group!r})", name,
                          field="train.state_group")
    label = doc.get("label") or {}
    for key in ("horizon", "history_frames"):
        if key in label:
            setattr(cfg, key, _typed(label[key], getattr(cfg, key), (name, 0, 0, f"label.{key}")))
    model = doc.get("model") or {}
    for key in ("v_max", "omega_max"):
        if key in model:
            setattr(cfg, key, _typed(model[key], getattr(cfg, key), (name, 0, 0, f"model.{key}")))
    if cfg.horizon < 1 or cfg.history_frames < 1:
        raise MepnavError("label.horizon and label.history_frames must be >= 1", name)
    return cfg


def load_config(path=None):
    """mepnav.yaml at `path`, or the defaults when path is None or empty."""
    if not path:
        return MepnavConfig()
    import yaml
    try:
        with open(path) as f:
            doc = yaml.safe_load(f)
    except OSError as e:
        raise MepnavError(f"cannot read: {e.strerror}", path) from None
    except yaml.YAMLError as e:
        raise MepnavError(f"not valid YAML: {str(e).splitlines()[0]}", path) from None
    return config_from_dict(doc, path)
