"""mepnav's model-error network in PyTorch (docs/scaling.md).

model.py    ModelErrorNet: docs/network.md layer by layer, parameters named as mepnav names them
weights.py  safetensors reading and writing with mepnav's __metadata__, both directions
data.py     MepnavDataset over mepnav-label directories, mepnav's preprocessing and time-block split
train.py    mepnav-train's recipe, on CPU or GPU, one process or torchrun + DistributedDataParallel
"""
from .config import MepnavConfig, load_config
from .errors import MepnavError

__all__ = ["MepnavConfig", "MepnavError", "load_config"]
