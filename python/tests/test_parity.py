"""PyTorch and mepnav predict the same on the same weights, both directions (docs/scaling.md)."""
import os

import cv2
import numpy as np
import torch

import common
from mepnav_torch.config import config_from_dict
from mepnav_torch.model import ModelErrorNet
from mepnav_torch.predict import predict
from mepnav_torch.weights import load_weights, read_safetensors, save_weights, write_safetensors

TOLERANCE = 1e-5  # max |mepnav - torch| / max |torch|


def mepnav_predict(weights, images, actions_csv, config):
    out = common.run([common.tool("mepnav-predict"), "--weights", weights, "--images", *images,
                      "--actions", actions_csv, "--config", config])
    return np.array([float(x) for x in out.stdout.split()])


class TorchToMepnav(common.TempDirTest):
    def check(self, network, horizon, metadata):
        torch.manual_seed(1)
        config_path = common.write_config(self.path("mepnav.yaml"), network, horizon=horizon)
        cfg = config_from_dict({"network": network, "label": {"horizon": horizon}})
        model = ModelErrorNet(cfg).initialize(seed=3).eval()
        weights = self.path("torch.safetensors")
        if metadata:
            save_weights(model, weights)
        else:  # what safetensors.torch.save_file(model.state_dict()) writes: no __metadata__
            write_safetensors(weights, model.state_dict())
        rng = np.random.default_rng(5)
        images = []
        for k in range(2):  # camera-sized frames of another size, so mepnav and torch both resize
            images.append(self.path(f"frame{k}.png"))
            cv2.imwrite(images[-1], rng.integers(0, 256, (120, 160, 3), dtype=np.uint8))
        actions = common.random_actions(16, horizon, seed=7)
        common.write_actions(self.path("actions.csv"), actions)
        ours = mepnav_predict(weights, images, self.path("actions.csv"), config_path)
        theirs = predict(model, images, actions).numpy()
        err = common.max_relative_error(ours, theirs)
        print(f"{'default' if not network else 'quick'} network, metadata {metadata}: max relative error {err:.3g} "
              f"(|tau~| up to {np.abs(theirs).max():.3g}, spread {theirs.std():.3g})")
        self.assertGreater(theirs.std(), 1e-4, "the outputs must differ between sequences for the check to mean anything")
        self.assertLessEqual(err, TOLERANCE)

    def test_default_network_with_mepnav_metadata(self):
        self.check({}, 20, True)

    def test_quick_network_as_written_by_safetensors_torch(self):
        self.check(common.QUICK_NETWORK, 20, False)


class MepnavToTorch(common.TempDirTest):
    def test_weights_from_mepnav_train(self):
        data = common.write_dataset(self.path("ds"), runs=2, samples_per_run=30)
        config = common.write_config(self.path("mepnav.yaml"), common.TINY_NETWORK,
                                     train={"epochs": 2, "batch": 8, "lr": 3e-3, "threads": 1, "val_block": 1.0})
        weights = self.path("mepnav.safetensors")
        common.run([common.tool("mepnav-train"), "--data", data, "--out", weights, "--config", config])
        cfg = config_from_dict({"network": common.TINY_NETWORK, "label": {"horizon": 4}})
        model = ModelErrorNet(cfg).eval()
        metadata = load_weights(model, weights)
        self.assertIn("training", metadata)  # a mepnav-train file, with its training record
        tensors, _ = read_safetensors(weights)
        for name, p in model.state_dict().items():
            np.testing.assert_array_equal(p.numpy(), tensors[name])
        images = [os.path.join(data, "images", "run_0_frame_0010.png"), os.path.join(data, "images", "run_0_frame_0008.png")]
        actions = common.random_actions(32, 4, seed=11)
        common.write_actions(self.path("actions.csv"), actions)
        ours = mepnav_predict(weights, images, self.path("actions.csv"), config)
        theirs = predict(model, images, actions).numpy()
        err = common.max_relative_error(ours, theirs)
        print(f"mepnav-train weights in torch: max relative error {err:.3g} (spread {theirs.std():.3g})")
        self.assertGreater(theirs.std(), 1e-5)
        self.assertLessEqual(err, TOLERANCE)


if __name__ == "__main__":
    import unittest
    unittest.main()
