"""The model-error network of docs/network.md in PyTorch (Polevoy et al. 2022, Fig. 3).

Parameter names and shapes equal mepnav's (docs/network.md, "Parameters"), so a state_dict and a mepnav
weights file are interchangeable (weights.py). Two output forms (`network.output`, SPEC-SHARED S2):
  paper     head1..headK over the H LSTM outputs concatenated in time order -> tau~ (B,)
  per_step  the same head layers on each LSTM output h_t separately -> e~_t (B, H), tau~ = max_t e~_t
"""
import math

import torch
import torch.nn as nn
import torch.nn.functional as F

from .config import MepnavConfig


class ModelErrorNet(nn.Module):
    def __init__(self, config: MepnavConfig):
        super().__init__()
        n = config.network
        self.config = config
        c, r, w = 3 * config.history_frames, n.image_rows, n.image_cols
        self.n_conv = len(n.conv_channels)
        for i, (o, k, s) in enumerate(zip(n.conv_channels, n.conv_kernels, n.conv_strides)):
            setattr(self, f"conv{i + 1}", nn.Conv2d(c, o, k, stride=s))  # padding 0 ("valid")
            c, r, w = o, (r - k) // s + 1, (w - k) // s + 1
            if r < 1 or w < 1:
                raise ValueError(f"network: the convolutions leave a {r} x {w} map for a "
                                 f"{n.image_rows} x {n.image_cols} image")
        self.fc1 = nn.Linear(c * r * w, n.image_fc)
        self.fc2 = nn.Linear(n.image_fc, n.image_embedding)
        self.init1 = nn.Linear(n.image_embedding, n.init_hidden)
        self.init2 = nn.Linear(n.init_hidden, 2 * n.lstm_hidden)
        self.act1 = nn.Linear(2, n.action_hidden)
        self.act2 = nn.Linear(n.action_hidden, n.action_embedding)
        self.lstm = nn.LSTM(n.action_embedding, n.lstm_hidden, num_layers=1, batch_first=True)
        self.per_step = n.output == "per_step"
        n_in = n.lstm_hidden if self.per_step else config.horizon * n.lstm_hidden
        widths = list(n.head_hidden) + [1]
        for i, n_out in enumerate(widths):
            setattr(self, f"head{i + 1}", nn.Linear(n_in, n_out))
            n_in = n_out
        self.n_head = len(widths)
        self.hidden, self.slope, self.horizon = n.lstm_hidden, n.leaky_slope, config.horizon
        # Plain attributes, not buffers: mepnav keeps the scales in __metadata__, not as tensors.
        self.scale = (config.v_max, config.omega_max)

    def encode(self, images):
        """Image branch: (B, 3(m+1), rows, cols) normalised -> (h0, c0), each (1, B, hidden)."""
        x = images
        for i in range(self.n_conv):
            x = F.relu(getattr(self, f"conv{i + 1}")(x))
        x = torch.flatten(x, 1)  # (channel, row, col) order, as mepnav
        x = self.fc2(F.relu(self.fc1(x)))
        hc = self.init2(F.relu(self.init1(x)))
        return hc[:, : self.hidden].unsqueeze(0).contiguous(), hc[:, self.hidden:].unsqueeze(0).contiguous()

    def head(self, z):
        for i in range(self.n_head - 1):
            z = F.leaky_relu(getattr(self, f"head{i + 1}")(z), self.slope)
        return getattr(self, f"head{self.n_head}")(z)

    def forward_outputs(self, images, actions):
        """paper: tau~ (B, 1); per_step: e~_t (B, H) (LSTM step t consumes u_{t-1})."""
        h0, c0 = self.encode(images)
        a = actions / actions.new_tensor(self.scale)  # the network normalises the raw commands itself
        a = self.act2(F.relu(self.act1(a)))
        out, _ = self.lstm(a, (h0, c0))  # (B, H, hidden): [h_1, ..., h_H]
        if self.per_step:
            return self.head(out).squeeze(2)
        return self.head(out.reshape(out.shape[0], -1))

    def forward(self, images, actions, outputs=False):
        """images (B, 3(m+1), rows, cols) preprocessed as data.py documents; actions (B, H, 2) raw
        (v m/s, omega rad/s). Returns tau~ (B,) in metres (per_step: max over the H steps), or with
        outputs=True what forward_outputs returns (the trainer calls it so, through DDP's forward)."""
        y = self.forward_outputs(images, actions)
        if outputs:
            return y
        return y.max(dim=1).values if self.per_step else y.squeeze(1)

    @torch.no_grad()
    def initialize(self, seed=0):
        """mepnav's scheme (ModelErrorNet::initialize): biases 0, He-uniform for layers followed by a
        (leaky) ReLU, Xavier-uniform for fc2, init2, act2, the last head layer and the LSTM. The random
        numbers are torch's (seeded), not mepnav's mt19937_64 stream: same distribution, other values.
        To start from exactly mepnav's weights, load them (weights.load_weights, train.py --init)."""
        g = torch.Generator().manual_seed(int(seed))
        relu_followed = {f"conv{i + 1}" for i in range(self.n_conv)} | {"fc1", "init1", "act1"}
        relu_followed |= {f"head{i + 1}" for i in range(self.n_head - 1)}
        for name, p in self.named_parameters():
            if "bias" in name:
                p.zero_()
                continue
            layer = name.split(".")[0]
            if layer == "lstm":
                fan_in, fan_out = p.shape[1], self.hidden
            else:
                fan_in = p[0].numel()
                fan_out = p.shape[0]
            bound = math.sqrt(6.0 / fan_in) if layer in relu_followed else math.sqrt(6.0 / (fan_in + fan_out))
            p.copy_((torch.rand(p.shape, generator=g) * 2 - 1) * bound)
        return self
