"""MepnavDataset reads mepnav's on-disk image cache (memory-mapped) and gives exactly what decoding gives;
stale entries are decoded again. (Equality with mepnav's own batches: tests/test_python_dataset.cpp.)"""
import os

import cv2
import numpy as np
import torch

import common
from mepnav_torch.config import config_from_dict
from mepnav_torch.data import MepnavDataset


class ImageCache(common.TempDirTest):
    def test_mepnav_cache_is_used_and_equals_decoding(self):
        a = common.write_dataset(self.path("a"), runs=1, samples_per_run=12, seed=1)
        b = common.write_dataset(self.path("b"), runs=1, samples_per_run=12, seed=2)
        config = common.write_config(self.path("mepnav.yaml"), common.TINY_NETWORK, train={"epochs": 1, "threads": 1})
        common.run([common.tool("mepnav-train"), "--data", a, "--data", b, "--out", self.path("w.safetensors"),
                    "--config", config])
        self.assertTrue(os.path.exists(os.path.join(a, "image_cache_12x16.bin")))
        cfg = config_from_dict({"network": common.TINY_NETWORK, "label": {"horizon": 4}})
        decoded = MepnavDataset([a, b], cfg, use_image_cache=False)
        cached = MepnavDataset([a, b], cfg)
        n_images = len(decoded.image_paths)
        self.assertEqual((decoded.cache_hits, cached.cache_hits), (0, n_images))
        self.assertTrue(all(isinstance(block, np.memmap) for block in cached._blocks))
        everything = range(len(decoded))
        for x, y in zip(decoded.batch(everything), cached.batch(everything)):
            self.assertTrue(torch.equal(x, y) or (torch.isnan(x).all() and torch.isnan(y).all()))

        # a changed image (new pixels, new modification time) is decoded again, not taken from the cache
        changed = os.path.join(a, "images", "run_0_frame_0005.png")
        cv2.imwrite(changed, np.full((24, 32, 3), 200, np.uint8))
        stat = os.stat(changed)
        os.utime(changed, ns=(stat.st_atime_ns, stat.st_mtime_ns + 10**9))
        fresh = MepnavDataset([a, b], cfg, use_image_cache=False)
        again = MepnavDataset([a, b], cfg)
        self.assertEqual(again.cache_hits, n_images - 1)
        self.assertIsInstance(again._blocks[1], np.memmap)  # b's cache is still whole
        self.assertFalse(isinstance(again._blocks[0], np.memmap))
        for x, y in zip(fresh.batch(everything), again.batch(everything)):
            self.assertTrue(torch.equal(x, y) or (torch.isnan(x).all() and torch.isnan(y).all()))
        k = fresh.image_paths.index(os.path.abspath(changed))
        self.assertTrue((fresh.frames([k]) == 200).all())

    def test_a_file_that_is_not_a_cache_is_ignored(self):
        a = common.write_dataset(self.path("a"), runs=1, samples_per_run=6)
        with open(os.path.join(a, "image_cache_12x16.bin"), "wb") as f:
            f.write(b"MEPNAVIC" + b"\x01\x00\x00\x00" + b"garbage")
        cfg = config_from_dict({"network": common.TINY_NETWORK, "label": {"horizon": 4}})
        d = MepnavDataset([a], cfg)
        self.assertEqual(d.cache_hits, 0)
        self.assertEqual(len(d), 6)


if __name__ == "__main__":
    import unittest
    unittest.main()
