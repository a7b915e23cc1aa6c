"""mepnav datasets (directories written by mepnav-label) as a torch Dataset, with mepnav's
preprocessing and its train/validation split (docs/training.md, "Data").

Preprocessing, the one place it is written down for Python (docs/network.md, "Input";
src/nn/image_input.cpp does the same in C++):
  1. cv2.imread(path, cv2.IMREAD_COLOR): 8-bit BGR (grey becomes B = G = R);
  2. resized to network.image_rows x network.image_cols with cv2.INTER_AREA, unless it already has
     that size;
  3. reordered to RGB, channels first: uint8 (3, rows, cols), planes R, G, B (cached per file);
  4. per sample, the m+1 frames (image_0 = current first) are stacked along channels and scaled in
     float32 as x / 127.5 - 1: channel 3 f + k is colour k of frame f.
Actions stay raw (v m/s, omega rad/s; the network divides by v_max, omega_max itself), float32 as
parsed from labels.csv. The tensors are bit for bit those of mepnav's Dataset::fill_batch (tested).
"""
import csv
import math
import os

import numpy as np
import torch

from .config import MepnavConfig
from .errors import MepnavError
from .mt19937_64 import MT19937_64

_FLOAT_MAX = float(np.finfo(np.float32).max)


def preprocess_frame(bgr, rows, cols):
    """Steps 2-3 above: an 8-bit BGR image (H, W, 3) -> uint8 (3, rows, cols), planes R, G, B."""
    import cv2
    if bgr.shape[0] != rows or bgr.shape[1] != cols:
        bgr = cv2.resize(bgr, (cols, rows), interpolation=cv2.INTER_AREA)
    return np.ascontiguousarray(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB).transpose(2, 0, 1))


def frames_to_input(frames_chw):
    """Step 4: a list of uint8 (3, rows, cols) frames, current first -> float32 (3(m+1), rows, cols)."""
    x = np.concatenate(frames_chw, 0).astype(np.float32)
    return x / np.float32(127.5) - np.float32(1.0)


# mepnav stores std::filesystem::last_write_time; libstdc++'s file clock counts from 2174-01-01, which
# is 6437664000 s after the Unix epoch of os.stat's st_mtime_ns (checked against a mepnav-written cache).
FILE_CLOCK_EPOCH_NS = 6437664000 * 10**9
_CACHE_MAGIC, _CACHE_VERSION = b"MEPNAVIC", 1


def read_image_cache_index(path, rows, cols):
    """mepnav's image cache file: "MEPNAVIC" | u32 version | u32 rows | u32 cols | u64 count, count x
    {u32 length | path | u64 size | i64 mtime}, then count x 3 x rows x cols bytes (little-endian).
    Returns (memory-mapped pixels (count, 3, rows, cols), {relative path: (size, mtime, slot)}) or None."""
    import struct
    try:
        with open(path, "rb") as f:
            head = f.read(28)
            if len(head) < 28 or head[:8] != _CACHE_MAGIC:
                return None
            version, r, c, count = struct.unpack("<IIIQ", head[8:])
            if version != _CACHE_VERSION or (r, c) != (rows, cols):
                return None
            entries, offset = {}, 28
            for slot in range(count):
                (length,) = struct.unpack("<I", f.read(4))
                key = f.read(length).decode()
                size, mtime = struct.unpack("<Qq", f.read(16))
                entries[key] = (size, mtime, slot)
                offset += 20 + length
        if os.path.getsize(path) != offset + count * 3 * rows * cols:
            return None
        mapped = np.memmap(path, np.uint8, "r", offset, (count, 3, rows, cols)) if count else np.zeros((0, 3, rows, cols), np.uint8)
        return mapped, entries
    except (OSError, struct.error, UnicodeDecodeError):
        return None


def _count_indexed(columns, prefix):
    n = 0
    while f"{prefix}{n}" in columns:
        n += 1
    return n


class MepnavDataset(torch.utils.data.Dataset):
    """Samples of one or more dataset directories, in file order (directory by directory).

    item i -> (images float32 (3(m+1), rows, cols), actions float32 (H, 2), tau float32 (),
               deviations float32 (H,): e_1..e_H of labels.csv, or NaN when the file has none)
    With config.network.output == "per_step" the e_1..e_H columns (SPEC-SHARED S1) are required.
    Other columns (x0, y0, yaw0, source, ...) are ignored. With use_image_cache, a directory's mepnav
    image cache (image_cache_RxC.bin) is used where current (memory-mapped when whole); `cache_hits`
    counts the images taken from caches.
    """

    def __init__(self, directories, config: MepnavConfig, use_image_cache=True):
        if isinstance(directories, (str, os.PathLike)):
            directories = [directories]
        if not directories:
            raise MepnavError("no dataset directory given")
        self.config = config
        H, F = config.horizon, config.history_frames
        rows, cols = config.network.image_rows, config.network.image_cols
        self.run_names, run_ids = [], {}
        runs, segments, times, taus, actions, devs, image_index = [], [], [], [], [], [], []
        paths, path_ids, first_ref, image_dir = [], {}, [], []
        for directory in directories:
            directory = os.fspath(directory)
            if not os.path.isdir(directory):
                raise MepnavError("dataset directory not found", directory)
            labels = os.path.join(directory, "labels.csv")
            if not os.path.exists(labels):
                raise MepnavError("missing labels.csv (expected a directory written by mepnav-label)", labels)
            try:
                with open(labels, newline="") as f:
                    table = list(csv.reader(f))
            except (OSError, UnicodeDecodeError, csv.Error) as e:
                raise MepnavError(f"cannot read: {e}", labels) from None
            if not table:
                raise MepnavError("empty file: no header", labels)
            header = [h.strip() for h in table[0]]
            col = {name: i for i, name in enumerate(header)}
            rows_ = table[1:]
            if not rows_:
                raise MepnavError("empty dataset: labels.csv has a header but no samples", labels)

            def need(name):
                if name not in col:
                    raise MepnavError("missing column", labels, 1, field=name)
                return col[name]
            c_run, c_seg, c_t, c_tau = need("run"), need("segment"), need("t"), need("tau")
            h = _count_indexed(col, "v_")
            if h == 0:
                need("v_0")
            if h != H:
                raise MepnavError(f"horizon differs: labels.csv has {h} action steps (v_0..v_{h - 1}) but the "
                                  f"configuration's label.horizon is {H}", labels, 1)
            m = _count_indexed(col, "image_")
            if m == 0:
                need("image_0")
            if m != F:
                raise MepnavError(f"history differs: labels.csv has {m} images per sample (image_0..image_{m - 1}) "
                                  f"but the configuration's label.history_frames is {F}", labels, 1)
            c_v = [need(f"v_{k}") for k in range(H)]
            c_w = [need(f"omega_{k}") for k in range(H)]
            c_img = [need(f"image_{k}") for k in range(F)]
            has_e = "e_1" in col
            if config.network.output == "per_step" and not has_e:
                raise MepnavError("missing column (network.output per_step trains on the per-step deviations "
                                  "e_1..e_H; relabel with a mepnav-label that writes them)", labels, 1, field="e_1")
            c_e = [need(f"e_{j}") for j in range(1, H + 1)] if has_e else []

            for r, row in enumerate(rows_):
                line = r + 2

                def text(c):
                    if c >= len(row):
                        raise MepnavError("missing value (row shorter than the header)", labels, line, c + 1,
                                          header[c])
                    return row[c].strip()

                def number(c, as_float32=True):
                    s = text(c)
                    if not s:
                        raise MepnavError("empty value, expected a number", labels, line, c + 1, header[c])
                    try:
                        v = float(s)
                    except ValueError:
                        v = math.nan
                    if not math.isfinite(v):
                        raise MepnavError(f"expected a finite number, got '{s}'", labels, line, c + 1, header[c])
                    if as_float32 and abs(v) > _FLOAT_MAX:
                        raise MepnavError(f"value {s} is outside the range of float", labels, line, c + 1, header[c])
                    return v
                run = text(c_run)
                if not run:
                    raise MepnavError("empty run id", labels, line, c_run + 1, "run")
                seg = number(c_seg, False)
                if seg < 0 or seg != math.floor(seg) or seg > 2**31 - 1:
                    raise MepnavError(f"expected a non-negative integer, got '{text(c_seg)}'", labels, line,
                                      c_seg + 1, "segment")
                tau = number(c_tau)
                if tau < 0:
                    raise MepnavError(f"tau is a norm and must be >= 0, got {text(c_tau)}", labels, line,
                                      c_tau + 1, "tau")
                if run not in run_ids:
                    run_ids[run] = len(self.run_names)
                    self.run_names.append(run)
                runs.append(run_ids[run])
                segments.append(int(seg))
                times.append(number(c_t, False))
                taus.append(tau)
                actions.append([(number(c_v[k]), number(c_w[k])) for k in range(H)])
                devs.append([number(c) for c in c_e] if has_e else [math.nan] * H)
                ids = []
                for k, c in enumerate(c_img):
                    p = text(c)
                    if not p:
                        raise MepnavError("empty image path", labels, line, c + 1, header[c])
                    full = os.path.normpath(os.path.abspath(p if os.path.isabs(p) else os.path.join(directory, p)))
                    if full not in path_ids:
                        path_ids[full] = len(paths)
                        paths.append(full)
                        first_ref.append((labels, line, c + 1, header[c], p))
                        image_dir.append(directory)
                    ids.append(path_ids[full])
                image_index.append(ids)

        self.run = np.asarray(runs, np.int64)
        self.segment = np.asarray(segments, np.int64)
        self.t = np.asarray(times, np.float64)
        self.tau = torch.tensor(np.asarray(taus, np.float32))
        self.actions = torch.tensor(np.asarray(actions, np.float32).reshape(-1, H, 2))
        self.deviations = torch.tensor(np.asarray(devs, np.float32).reshape(-1, H))
        self.image_index = np.asarray(image_index, np.int64).reshape(-1, F)
        self.image_paths = paths
        # The decoded images in blocks of consecutive image indices, one per directory (the images a
        # directory names first are consecutive): a directory whose mepnav image cache holds all of them,
        # in order and current, is the memory-mapped cache itself (shared by every process on the
        # machine through the page cache); any other is decoded into memory.
        self._block_start, self._blocks = [], []
        self.cache_hits = 0
        for d in dict.fromkeys(image_dir):
            members = [i for i, x in enumerate(image_dir) if x == d]
            start, stop = members[0], members[-1] + 1
            assert members == list(range(start, stop))
            block, hits, cache = None, np.zeros(stop - start, bool), None
            if use_image_cache:
                block, hits, cache = self._from_cache(d, start, stop, rows, cols)
            if block is None:
                block = np.zeros((stop - start, 3, rows, cols), np.uint8)
                self._decode(first_ref, rows, cols, start, stop, block, hits, cache)
            self.cache_hits += int(hits.sum())
            self._block_start.append(start)
            self._blocks.append(block)

    def _from_cache(self, directory, start, stop, rows, cols):
        """mepnav's on-disk image cache (DIR/image_cache_RxC.bin, docs/training.md "Image cache"): an
        entry counts when the image file's size and modification time still match, as mepnav decides.
        Returns (the memory-mapped block when every image is there in order, else None; hits; (mapped
        file, slot per image) for the hits). Never an error: what is unusable is decoded."""
        hits = np.zeros(stop - start, bool)
        index = read_image_cache_index(os.path.join(directory, f"image_cache_{rows}x{cols}.bin"), rows, cols)
        if index is None:
            return None, hits, None
        mapped, entries = index
        base, slots = os.path.abspath(directory), []
        for k in range(start, stop):
            e = entries.get(os.path.relpath(self.image_paths[k], base))
            try:
                st = os.stat(self.image_paths[k])
            except OSError:
                e = None
            ok = e is not None and st.st_size == e[0] and st.st_mtime_ns - FILE_CLOCK_EPOCH_NS == e[1]
            hits[k - start] = ok
            slots.append(e[2] if ok else -1)
        if hits.all() and slots == list(range(len(slots))) and len(mapped) == len(slots):
            return mapped, hits, None
        return None, hits, (mapped, slots)

    def _decode(self, first_ref, rows, cols, start, stop, block, hits, cache):
        import cv2
        for i in range(start, stop):
            if hits[i - start]:
                block[i - start] = cache[0][cache[1][i - start]]
                continue
            path = self.image_paths[i]
            labels, line, column, field, written = first_ref[i]
            shown = f"'{written}'" + (f" ({path})" if written != path else "")
            if not os.path.isfile(path):
                raise MepnavError(f"image {shown}: file not found", labels, line, column, field)
            image = cv2.imread(path, cv2.IMREAD_COLOR)
            if image is None or image.size == 0:
                raise MepnavError(f"image {shown}: cannot decode image (not a PNG/JPEG OpenCV can read, or "
                                  "truncated)", labels, line, column, field)
            block[i - start] = preprocess_frame(image, rows, cols)

    def frames(self, image_ids):
        """uint8 (len, 3, rows, cols) of the given image indices."""
        ids = np.asarray(image_ids, np.int64).reshape(-1)
        which = np.searchsorted(self._block_start, ids, side="right") - 1
        if len(self._blocks) == 1:
            return np.asarray(self._blocks[0][ids])
        out = np.empty((len(ids),) + self._blocks[0].shape[1:], np.uint8)
        for b in np.unique(which):
            sel = which == b
            out[sel] = self._blocks[b][ids[sel] - self._block_start[b]]
        return out

    def __len__(self):
        return len(self.tau)

    def images(self, i):
        return torch.from_numpy(frames_to_input(list(self.frames(self.image_index[i]))))

    def __getitem__(self, i):
        return self.images(i), self.actions[i], self.tau[i], self.deviations[i]

    def split(self, val_fraction=None, seed=None, block_seconds=None):
        """mepnav's Dataset::split, the same indices for the same data and seed (docs/training.md,
        "Split"): groups (run, segment), contiguous blocks of block_seconds from each group's first t,
        blocks shuffled with mt19937_64(seed) (Fisher-Yates as mepnav writes it), greedily to validation
        while that brings the count closer to round(val_fraction N). Returns (train, validation), both
        ascending lists of sample indices."""
        tr = self.config.train
        val_fraction = tr.val_fraction if val_fraction is None else val_fraction
        seed = tr.seed if seed is None else seed
        block_seconds = tr.val_block if block_seconds is None else block_seconds
        if not (0.0 <= val_fraction < 1.0):
            raise MepnavError(f"must be in [0, 1), got {val_fraction}", field="train.val_fraction")
        groups = {}
        for i in range(len(self)):
            groups.setdefault((int(self.run[i]), int(self.segment[i])), []).append(i)
        blocks = []
        for key in sorted(groups):
            members = sorted(groups[key], key=lambda i: self.t[i])  # stable, as std::stable_sort
            t_first, current = self.t[members[0]], None
            for i in members:
                j = math.floor((self.t[i] - t_first) / block_seconds + 1e-9)
                if j != current:
                    blocks.append([])
                    current = j
                blocks[-1].append(i)
        order = list(range(len(blocks)))
        rng = MT19937_64(seed)
        for k in range(len(order), 1, -1):
            j = rng() % k
            order[k - 1], order[j] = order[j], order[k - 1]
        target = math.floor(val_fraction * len(self) + 0.5)  # std::round, halves away from zero
        in_val, count = [False] * len(blocks), 0
        for k in order:
            with_block = count + len(blocks[k])
            if abs(with_block - target) < abs(count - target):
                in_val[k], count = True, with_block
        if count == 0 and val_fraction > 0 and len(blocks) >= 2:
            in_val[order[0]] = True
        train = sorted(i for k, b in enumerate(blocks) if not in_val[k] for i in b)
        validation = sorted(i for k, b in enumerate(blocks) if in_val[k] for i in b)
        return train, validation

    def batch(self, indices):
        """Samples `indices`, in that order, as stacked tensors (images, actions, tau, deviations): the
        layout of mepnav's Batch (images NCHW, actions (B, H, 2) raw, tau (B,))."""
        idx = np.asarray(list(indices), np.int64)
        f = self.image_index.shape[1]
        frames = self.frames(self.image_index[idx])  # (B (m+1), 3, rows, cols) uint8, current frame first
        b, rows, cols = len(idx), frames.shape[2], frames.shape[3]
        images = frames.reshape(b, 3 * f, rows, cols).astype(np.float32) / np.float32(127.5) - np.float32(1.0)
        t = torch.from_numpy(idx)
        return torch.from_numpy(images), self.actions[t], self.tau[t], self.deviations[t]
