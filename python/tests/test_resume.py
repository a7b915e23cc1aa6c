"""train.py --stop-after / --resume: an interrupted and resumed run equals an uninterrupted one bit for
bit; a checkpoint of another run is refused in one line."""
import os

import numpy as np

import common
from mepnav_torch.weights import read_safetensors

TRAIN = {"epochs": 3, "batch": 8, "lr": 1e-3, "val_block": 1.0, "val_fraction": 0.2, "seed": 2}


class Resume(common.TempDirTest):
    def train(self, directory, config, *extra, check=True):
        os.makedirs(self.path(directory), exist_ok=True)
        return common.train(["--data", self.data, "--out", self.path(directory, "w.safetensors"), "--config", config,
                             "--device", "cpu", "--threads", "1", *extra], check=check)

    def test_interrupted_and_resumed_equals_uninterrupted(self):
        self.data = common.write_dataset(self.path("ds"), runs=2, samples_per_run=30, seed=3)
        config = common.write_config(self.path("mepnav.yaml"), common.TINY_NETWORK, train=TRAIN)
        self.train("whole", config)
        out = self.train("parts", config, "--stop-after", "1")
        self.assertIn("stopped after epoch 1", out.stderr)
        self.assertFalse(os.path.exists(self.path("parts", "w.safetensors")))
        out = self.train("parts", config, "--resume")
        self.assertIn("resuming after epoch 1", out.stderr)
        whole, _ = read_safetensors(self.path("whole", "w.safetensors"))
        parts, _ = read_safetensors(self.path("parts", "w.safetensors"))
        for name in whole:
            np.testing.assert_array_equal(whole[name], parts[name], err_msg=name)
        logs = []
        for d in ("whole", "parts"):
            with open(self.path(d, "train_log.csv")) as f:
                logs.append([line.split(",")[:3] for line in f.read().splitlines()])  # without the seconds
        self.assertEqual(logs[0], logs[1])
        self.assertEqual(len(logs[0]), 1 + TRAIN["epochs"])

        # another learning rate: not the same run
        other = common.write_config(self.path("other.yaml"), common.TINY_NETWORK, train=dict(TRAIN, lr=2e-3))
        bad = self.train("parts", other, "--resume", check=False)
        self.assertEqual(bad.returncode, 2)
        self.assertEqual(len(bad.stderr.strip().splitlines()), 1, bad.stderr)
        self.assertIn("w.safetensors.torch-checkpoint", bad.stderr)
        self.assertIn("a checkpoint of a different run (train differ)", bad.stderr)


if __name__ == "__main__":
    import unittest
    unittest.main()
