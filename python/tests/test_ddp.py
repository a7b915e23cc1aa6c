"""torchrun + DistributedDataParallel on CPU (gloo): 2 processes train the same weights as 1 process with
the same global batch; the recipe matches mepnav-train's; mepnav-plan takes the result as it is."""
import json
import os
import sys

import numpy as np

import common
from mepnav_torch.config import load_config
from mepnav_torch.model import ModelErrorNet
from mepnav_torch.weights import read_safetensors, save_weights

TRAIN = {"epochs": 2, "batch": 8, "lr": 1e-3, "threads": 1, "val_block": 1.0, "val_fraction": 0.2, "seed": 4}


def torchrun():
    path = os.path.join(os.path.dirname(sys.executable), "torchrun")
    # --redirects 2 --tee 2: Debian 12's torch 1.13 under Python 3.11 cannot parse the default "0" (its
    # Std.from_str iterates an IntFlag, which no longer yields the zero member) and fails with
    # "'NoneType' object has no attribute 'get'"; 2 (stderr to a log file and the console) parses.
    return ([path] if os.path.exists(path) else [sys.executable, "-m", "torch.distributed.run"]) + \
        ["--redirects", "2", "--tee", "2"]


def max_difference(a, b):
    ta, _ = read_safetensors(a)
    tb, _ = read_safetensors(b)
    assert sorted(ta) == sorted(tb)
    return max(float(np.max(np.abs(ta[k] - tb[k]))) for k in ta), max(float(np.max(np.abs(ta[k]))) for k in ta)


class DistributedTraining(common.TempDirTest):
    def setUp(self):
        super().setUp()
        # 2 runs x 30 samples, 3 s each: 6 blocks of 1 s; 12 validation samples, 48 training, 6 batches of 8
        self.data = common.write_dataset(self.path("ds"), runs=2, samples_per_run=30, seed=2)
        self.config = common.write_config(self.path("mepnav.yaml"), common.TINY_NETWORK, train=TRAIN)

    def initial_weights(self, seed):
        path = self.path(f"init{seed}.safetensors")
        save_weights(ModelErrorNet(load_config(self.config)).initialize(seed), path)
        return path

    def train(self, out, processes=1, init=None):
        os.makedirs(os.path.dirname(out), exist_ok=True)
        args = ["--data", self.data, "--out", out, "--config", self.config, "--device", "cpu", "--threads", "1"]
        if init:
            args += ["--init", init]
        if processes == 1:
            return common.train(args)
        else:
            cmd = torchrun() + ["--standalone", "--nnodes", "1", "--nproc_per_node", str(processes),
                                "-m", "mepnav_torch.train"] + args
        return common.run(cmd)

    def test_two_processes_equal_one_and_mepnav_plans_with_the_result(self):
        one, two = self.path("one", "w.safetensors"), self.path("two", "w.safetensors")
        self.train(one, 1)
        self.train(two, 2)
        for out in (one, two):
            with open(os.path.join(os.path.dirname(out), "train_log.csv")) as f:
                self.assertEqual(len(f.read().strip().splitlines()), 1 + TRAIN["epochs"])
        _, meta = read_safetensors(two)
        info = json.loads(meta["training"])
        self.assertEqual((info["processes"], info["epochs_run"], info["train_samples"], info["validation_samples"]),
                         (2, 2, 50, 10))  # 6 blocks of 10; 7 batches, the last of 2 (one per rank)
        diff, scale = max_difference(one, two)
        print(f"1 vs 2 processes after 2 epochs (14 Adam steps, the last of each epoch on 2 samples): max |w1 - w2| = {diff:.3g} (|w| up to {scale:.3g})")
        self.assertLessEqual(diff, 1e-5)
        # and differs from the initial weights, so the comparison is not of two untrained files
        init = self.initial_weights(TRAIN["seed"])
        moved, _ = max_difference(one, init)
        self.assertGreater(moved, 100 * max(diff, 1e-7))

        images = [os.path.join(self.data, "images", "run_1_frame_0012.png"),
                  os.path.join(self.data, "images", "run_1_frame_0010.png")]
        out = common.run([common.tool("mepnav-plan"), "--weights", two, "--images", *images, "--state", "0,0,0",
                          "--goal", "5,1", "--config", self.config])
        command = json.loads(out.stdout)
        self.assertEqual(command["status"], "ok", out.stdout)
        self.assertTrue(0.0 <= command["v"] <= 0.8 and -1.0 <= command["omega"] <= 1.0, out.stdout)
        self.assertGreater(command["effective_samples"], 0.0, out.stdout)
        # and it refuses weights for another network, naming the file
        bad = common.run([common.tool("mepnav-plan"), "--weights", two, "--images", *images, "--state", "0,0,0",
                          "--goal", "5,1"], check=False)
        self.assertEqual(bad.returncode, 1)
        self.assertIn(two, bad.stderr)

    def test_same_recipe_as_mepnav_train(self):
        """From the same initial weights, mepnav-train and mepnav_torch.train draw the same split and the
        same batches and take the same Adam steps: the weights after 2 epochs agree to float rounding."""
        init = self.initial_weights(9)
        ours = self.path("torch", "w.safetensors")
        theirs = self.path("mepnav", "w.safetensors")
        self.train(ours, 1, init=init)
        os.makedirs(os.path.dirname(theirs))
        common.run([common.tool("mepnav-train"), "--data", self.data, "--out", theirs, "--config", self.config,
                    "--init", init])
        diff, scale = max_difference(ours, theirs)
        _, mt = read_safetensors(theirs)
        _, tt = read_safetensors(ours)
        m_info, t_info = json.loads(mt["training"]), json.loads(tt["training"])
        print(f"mepnav-train vs mepnav_torch.train from the same weights: max |w| difference {diff:.3g}; "
              f"best validation MSE {m_info['best_validation_mse']:.9g} vs {t_info['best_validation_mse']:.9g}")
        self.assertEqual((m_info["train_samples"], m_info["validation_samples"]),
                         (t_info["train_samples"], t_info["validation_samples"]))
        self.assertEqual(m_info["best_epoch"], t_info["best_epoch"])
        self.assertLessEqual(diff, 1e-4)
        self.assertLessEqual(abs(m_info["best_validation_mse"] - t_info["best_validation_mse"]),
                             1e-5 * m_info["best_validation_mse"] + 1e-9)


if __name__ == "__main__":
    import unittest
    unittest.main()
