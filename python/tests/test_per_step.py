"""network.output: per_step (SPEC-SHARED S2) in PyTorch, and against mepnav once mepnav's config accepts
network.output (detected: until then the parity test skips and says why)."""
import os

import numpy as np
import torch

import common
from mepnav_torch.config import config_from_dict
from mepnav_torch.model import ModelErrorNet
from mepnav_torch.predict import predict
from mepnav_torch.weights import save_weights
from test_parity import TOLERANCE, mepnav_predict


class PerStep(common.TempDirTest):
    def test_head_per_step_and_tau_is_the_max(self):
        cfg = config_from_dict({"network": dict(common.TINY_NETWORK, output="per_step"), "label": {"horizon": 4}})
        model = ModelErrorNet(cfg).initialize(1).eval()
        self.assertEqual(tuple(model.state_dict()["head1.weight"].shape), (5, 3))  # [head_hidden[0], lstm_hidden]
        images = torch.rand(3, 6, 12, 16) * 2 - 1
        actions = torch.as_tensor(common.random_actions(3, 4, seed=2))
        steps = model(images, actions, outputs=True)
        self.assertEqual(tuple(steps.shape), (3, 4))
        torch.testing.assert_close(model(images, actions), steps.max(dim=1).values)
        # step t is the head on the LSTM output h_t alone
        h0, c0 = model.encode(images)
        out, _ = model.lstm(model.act2(torch.relu(model.act1(actions / actions.new_tensor(model.scale)))), (h0, c0))
        torch.testing.assert_close(steps[:, 2], model.head(out[:, 2]).squeeze(1))

    def test_training_per_step_fits_the_deviations(self):
        """train.py with network.output per_step: the loss is the mean over samples and steps of
        (e~_t - e_t)^2; the best validation MSE it records is that loss of the weights it wrote."""
        import json
        from mepnav_torch.data import MepnavDataset
        from mepnav_torch.weights import load_weights
        data = common.write_dataset(self.path("ds"), runs=2, samples_per_run=30, deviations=True, seed=5)
        network = dict(common.TINY_NETWORK, output="per_step")
        config = common.write_config(self.path("mepnav.yaml"), network,
                                     train={"epochs": 3, "batch": 8, "lr": 3e-3, "val_block": 1.0, "val_fraction": 0.2})
        weights = self.path("w.safetensors")
        common.train(["--data", data, "--out", weights, "--config", config, "--device", "cpu", "--threads", "1"])
        cfg = config_from_dict({"network": network, "label": {"horizon": 4},
                                "train": {"val_block": 1.0, "val_fraction": 0.2}})
        model = ModelErrorNet(cfg).eval()
        info = json.loads(load_weights(model, weights)["training"])
        ds = MepnavDataset([data], cfg)
        _, validation = ds.split()
        images, actions, _, deviations = ds.batch(validation)
        with torch.no_grad():
            mse = float(((model(images, actions, outputs=True) - deviations) ** 2).mean())
        print(f"per_step training: best validation MSE {info['best_validation_mse']:.6g} (recomputed {mse:.6g})")
        self.assertAlmostEqual(mse, info["best_validation_mse"], delta=1e-6 * max(1.0, mse))
        self.assertEqual(info["validation_samples"], len(validation))

    def test_mepnav_export_takes_torch_per_step_weights(self):
        """mepnav-export recognises a per_step file by its metadata and writes the per_step graph
        (numbers checked in test_onnx_export); weights for another horizon are one line naming the file."""
        cfg = config_from_dict({"network": dict(common.TINY_NETWORK, output="per_step"), "label": {"horizon": 4}})
        weights = self.path("w.safetensors")
        save_weights(ModelErrorNet(cfg).initialize(4), weights)
        # mepnav's config has no network.output on this branch: the file's metadata decides the head
        config = common.write_config(self.path("mepnav.yaml"), common.TINY_NETWORK)
        out = common.run([common.tool("mepnav-export"), "--weights", weights, "--onnx", self.path("m.onnx"),
                          "--config", config])
        self.assertIn("per_step head", out.stderr)
        self.assertGreater(os.path.getsize(self.path("m.onnx")), 1000)
        other = common.write_config(self.path("h5.yaml"), common.TINY_NETWORK, horizon=5)
        bad = common.run([common.tool("mepnav-export"), "--weights", weights, "--onnx", self.path("bad.onnx"),
                          "--config", other], check=False)
        self.assertEqual(bad.returncode, 1)
        self.assertEqual(len(bad.stderr.strip().splitlines()), 1, bad.stderr)
        self.assertIn(weights, bad.stderr)
        self.assertIn("horizon", bad.stderr)
        self.assertFalse(os.path.exists(self.path("bad.onnx")))

    def test_mepnav_predicts_the_same(self):
        network = dict(common.TINY_NETWORK, output="per_step")
        config = common.write_config(self.path("mepnav.yaml"), network)
        cfg = config_from_dict({"network": network, "label": {"horizon": 4}})
        model = ModelErrorNet(cfg).initialize(2).eval()
        weights = self.path("w.safetensors")
        save_weights(model, weights)
        data = common.write_dataset(self.path("ds"), runs=1, samples_per_run=5)
        images = [f"{data}/images/run_0_frame_0004.png", f"{data}/images/run_0_frame_0002.png"]
        actions = common.random_actions(16, 4, seed=3)
        common.write_actions(self.path("a.csv"), actions)
        out = common.run([common.tool("mepnav-predict"), "--weights", weights, "--images", *images, "--actions",
                          self.path("a.csv"), "--config", config], check=False)
        if out.returncode != 0 and "output" in out.stderr and "unknown" in out.stderr.lower():
            self.skipTest("this mepnav build does not accept network.output yet: " + out.stderr.strip())
        self.assertEqual(out.returncode, 0, out.stderr)
        ours = np.array([float(x) for x in out.stdout.split()])
        theirs = predict(model, images, actions).numpy()
        err = common.max_relative_error(ours, theirs)
        print(f"per_step: max relative error {err:.3g}")
        self.assertLessEqual(err, TOLERANCE)


if __name__ == "__main__":
    import unittest
    unittest.main()
