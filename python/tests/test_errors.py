"""Bad input: one clear line each (a weights file that does not fit the config, a dataset with another
horizon, a per_step network on a dataset without e_1..e_H)."""
import sys

import common
from mepnav_torch.config import config_from_dict
from mepnav_torch.data import MepnavDataset
from mepnav_torch.errors import MepnavError
from mepnav_torch.model import ModelErrorNet
from mepnav_torch.weights import load_weights, save_weights, write_safetensors


def tiny(**network):
    return config_from_dict({"network": dict(common.TINY_NETWORK, **network), "label": {"horizon": 4}})


class BadInput(common.TempDirTest):
    def assertOneLine(self, error, *parts):
        text = str(error)
        self.assertNotIn("\n", text)
        for p in parts:
            self.assertIn(p, text)

    def test_weights_whose_shapes_do_not_fit_the_config(self):
        path = self.path("w.safetensors")
        write_safetensors(path, ModelErrorNet(tiny(lstm_hidden=5)).state_dict())  # torch-style, no metadata
        with self.assertRaises(MepnavError) as e:
            load_weights(ModelErrorNet(tiny()), path)
        self.assertOneLine(e.exception, path, "field 'init2.weight'", "shape [10, 6]", "needs [6, 6]")
        # the head's shape depends on the horizon: the hint says so
        write_safetensors(path, ModelErrorNet(config_from_dict({"network": common.TINY_NETWORK,
                                                                "label": {"horizon": 6}})).state_dict())
        with self.assertRaises(MepnavError) as e:
            load_weights(ModelErrorNet(tiny()), path)
        self.assertOneLine(e.exception, path, "head1.weight", "label.horizon x network.lstm_hidden = 4 x 3")

    def test_mepnav_metadata_that_disagrees_with_the_config(self):
        path = self.path("w.safetensors")
        save_weights(ModelErrorNet(tiny(leaky_slope=0.2)), path)
        with self.assertRaises(MepnavError) as e:
            load_weights(ModelErrorNet(tiny()), path)
        self.assertOneLine(e.exception, path, "network.leaky_slope = 0.2", "0.01")
        save_weights(ModelErrorNet(tiny(output="per_step")), path)
        with self.assertRaises(MepnavError) as e:
            load_weights(ModelErrorNet(tiny()), path)
        self.assertOneLine(e.exception, path, 'network.output = "per_step"', '"paper"')

    def test_dataset_with_another_horizon(self):
        data = common.write_dataset(self.path("ds"), runs=1, samples_per_run=5, horizon=5)
        with self.assertRaises(MepnavError) as e:
            MepnavDataset([data], tiny())
        self.assertOneLine(e.exception, "ds/labels.csv:1:", "horizon differs", "5 action steps (v_0..v_4)",
                           "label.horizon is 4")
        # the trainer reports it as one line and exits 2
        config = common.write_config(self.path("mepnav.yaml"), common.TINY_NETWORK)
        out = common.run([sys.executable, "-m", "mepnav_torch.train", "--data", data, "--out", self.path("w"),
                          "--config", config], check=False)
        self.assertEqual(out.returncode, 2)
        self.assertEqual(len(out.stderr.strip().splitlines()), 1, out.stderr)
        self.assertIn("horizon differs", out.stderr)

    def test_per_step_needs_the_deviation_columns(self):
        data = common.write_dataset(self.path("ds"), runs=1, samples_per_run=5)
        with self.assertRaises(MepnavError) as e:
            MepnavDataset([data], tiny(output="per_step"))
        self.assertOneLine(e.exception, "labels.csv:1:", "field 'e_1'", "missing column")
        with_e = common.write_dataset(self.path("ds_e"), runs=1, samples_per_run=5, deviations=True)
        d = MepnavDataset([with_e], tiny(output="per_step"))
        self.assertEqual(tuple(d[0][3].shape), (4,))
        self.assertAlmostEqual(float(d[0][3].max()), float(d[0][2]), places=6)  # tau = max_j e_j

    def test_bad_number_names_line_and_column(self):
        data = common.write_dataset(self.path("ds"), runs=1, samples_per_run=5)
        path = self.path("ds", "labels.csv")
        lines = open(path).read().splitlines()
        fields = lines[3].split(",")
        fields[3] = "abc"
        lines[3] = ",".join(fields)
        open(path, "w").write("\n".join(lines) + "\n")
        with self.assertRaises(MepnavError) as e:
            MepnavDataset([data], tiny())
        self.assertOneLine(e.exception, "labels.csv:4:4:", "field 'tau'", "expected a finite number, got 'abc'")

    def test_mirror_augmentation_is_refused_not_dropped(self):
        # train.mirror is the C++ trainer's; the PyTorch one says so instead of training without it.
        with self.assertRaises(MepnavError) as e:
            config_from_dict({"train": {"mirror": True}}, "m.yaml")
        self.assertOneLine(e.exception, "m.yaml", "train.mirror")
        config_from_dict({"train": {"mirror": False}}, "m.yaml")  # the C++ default, as to_yaml writes it

    def test_ranking_loss_is_refused_not_dropped(self):
        # train.rank_weight is the C++ trainer's too; 0 (the default, as to_yaml writes it) is accepted.
        with self.assertRaises(MepnavError) as e:
            config_from_dict({"train": {"rank_weight": 0.5}}, "m.yaml")
        self.assertOneLine(e.exception, "m.yaml", "train.rank_weight")
        config_from_dict({"train": {"rank_weight": 0.0, "rank_margin": 0.05, "rank_temperature": 0.05}}, "m.yaml")

    def test_state_groups_are_refused_not_dropped(self):
        # train.state_group (the C++ trainer's epoch order) likewise; 0, its default, is accepted.
        with self.assertRaises(MepnavError) as e:
            config_from_dict({"train": {"state_group": 4}}, "m.yaml")
        self.assertOneLine(e.exception, "m.yaml", "train.state_group")
        config_from_dict({"train": {"state_group": 0}}, "m.yaml")

    def test_path_features_are_refused_not_dropped(self):
        # network.path_layers is the C++ network's; the twin refuses it rather than build another net.
        with self.assertRaises(MepnavError) as e:
            config_from_dict({"network": {"path_layers": [2, 3]}}, "p.yaml")
        self.assertOneLine(e.exception, "p.yaml", "network.path_layers")
        # the C++ default, as to_yaml writes it
        config_from_dict({"network": {"path_layers": [], "path_heights": [0.0, 0.6]}}, "p.yaml")

    def test_fc1_weights_is_read_and_checked(self):
        # network.fc1_weights is the C++ planner's storage of fc1 (the network is float either way): a
        # mepnav.yaml with it works here too, and a bad value is named like any other.
        config_from_dict({"network": {"fc1_weights": "bf16"}}, "f.yaml")
        config_from_dict({"network": {"fc1_weights": "float"}}, "f.yaml")
        with self.assertRaises(MepnavError) as e:
            config_from_dict({"network": {"fc1_weights": "fp16"}}, "f.yaml")
        self.assertOneLine(e.exception, "f.yaml", "network.fc1_weights")


if __name__ == "__main__":
    import unittest
    unittest.main()
