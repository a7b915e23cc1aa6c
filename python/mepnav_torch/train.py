"""mepnav-train's recipe in PyTorch (docs/training.md, "Trainer"; paper "Training"), on CPU or GPU, in
one process or several with torchrun and DistributedDataParallel.

    python3 -m mepnav_torch.train --data DS [--data DS2 ...] --out W.safetensors [--config mepnav.yaml]
    torchrun --nproc_per_node 4 -m mepnav_torch.train --data DS --out W.safetensors --config mepnav.yaml

What is the same as mepnav-train, for the same data and train: settings:
  - the split (Dataset::split: 10 s time blocks, mt19937_64(seed)), the shuffling of each epoch
    (Fisher-Yates on mt19937_64(seed ^ 0x6a09e667f3bcc908), mepnav's order), train.batch samples per
    optimizer step, Adam (lr, betas 0.9/0.999, eps 1e-8), the loss (batch mean of (tau~ - tau)^2; for
    network.output per_step the mean over samples and steps of (e~_t - e_t)^2), the validation MSE over
    the whole validation split, the best-epoch weights, the plateau stop (|val_e - val_{e-1}| <
    min_delta for `patience` epochs);
  - the output: a safetensors file with mepnav's __metadata__ and a `training` entry, train_log.csv.
What differs: the seeded initialisation draws torch's random numbers (use --init W for mepnav's).

With W processes, every global batch of train.batch samples is shared out (sample k of the batch to
rank k mod W); each rank's loss is its sum of squared errors x W / batch, and DDP averages gradients
over ranks, so each step's gradient is the gradient of the global batch mean, whatever W. Results match
one process up to float summation order (tested: 2 processes vs 1 on CPU). Rank 0 writes the outputs.
"""
import argparse
import dataclasses
import json
import math
import os
import sys
import time

import torch
import torch.distributed as dist

from .config import load_config
from .data import MepnavDataset
from .errors import MepnavError
from .model import ModelErrorNet
from .mt19937_64 import MT19937_64
from .weights import load_weights, save_weights

SHUFFLE_SEED_XOR = 0x6A09E667F3BCC908  # src/train/trainer.cpp: the shuffling generator's seed


def squared_error_sum(net, per_step, images, actions, tau, deviations):
    """Sum of squared errors over the samples (per_step: over samples and steps, against e_1..e_H).
    `net` is the model or its DistributedDataParallel wrapper (whose forward does the gradient sync)."""
    y = net(images, actions, outputs=True)
    target = deviations if per_step else tau.unsqueeze(1)
    return ((y - target) ** 2).sum()


class Trainer:
    def __init__(self, config, dataset, device, rank=0, world=1, log=None):
        self.config, self.data, self.device, self.rank, self.world = config, dataset, device, rank, world
        self.log = log if log is not None else sys.stderr

    def evaluate(self, model, indices, chunk=256):
        """MSE over `indices` (shared out over ranks, summed with all_reduce)."""
        mine = indices[self.rank::self.world]
        sse = torch.zeros((), dtype=torch.float64)
        with torch.no_grad():
            for s in range(0, len(mine), chunk):
                batch = [t.to(self.device) for t in self.data.batch(mine[s:s + chunk])]
                sse += squared_error_sum(model, model.per_step, *batch).double().cpu()
        if self.world > 1:
            dist.all_reduce(sse)
        steps = self.config.horizon if model.per_step else 1
        return sse.item() / (len(indices) * steps)

    def identity(self):
        """What a checkpoint must match to be resumed: the data size and every setting of the result."""
        cfg = self.config
        return {"samples": len(self.data), "train": dataclasses.asdict(cfg.train), "network": cfg.network.to_json(),
                "horizon": cfg.horizon, "history_frames": cfg.history_frames, "v_max": cfg.v_max,
                "omega_max": cfg.omega_max}

    def run(self, out, init=None, resume=False, stop_after=0):
        """Trains and writes `out` (rank 0). After every epoch rank 0 also writes OUT.torch-checkpoint
        (weights, best weights, Adam state, the shuffling generator, the log); resume=True continues
        from it exactly (same weights as an uninterrupted run, tested). stop_after=K stops after epoch K
        as an interruption would (for time-limited jobs): checkpoint written, `out` not."""
        cfg, tr = self.config, self.config.train
        if len(self.data) == 0:
            raise MepnavError("empty dataset: no samples to train on")
        train, validation = self.data.split(tr.val_fraction, tr.seed, tr.val_block)
        if not train:
            raise MepnavError(f"the training split is empty ({len(self.data)} samples, train.val_fraction "
                              f"{tr.val_fraction})")
        model = ModelErrorNet(cfg)
        if init:
            load_weights(model, init)
        else:
            model.initialize(tr.seed)
        model.to(self.device)
        net = model
        if self.world > 1:
            net = torch.nn.parallel.DistributedDataParallel(
                model, device_ids=[self.device.index] if self.device.type == "cuda" else None)
        opt = torch.optim.Adam(model.parameters(), lr=tr.lr, betas=(0.9, 0.999), eps=1e-8, weight_decay=0)
        rng = MT19937_64(tr.seed ^ SHUFFLE_SEED_XOR)
        steps = cfg.horizon if model.per_step else 1
        mean_tau = float(self.data.tau[train].double().mean())
        ref = validation if validation else train
        constant_mse = float(((self.data.tau[ref].double() - mean_tau) ** 2).mean())
        best, best_val, best_epoch, prev_val, plateau, records = None, math.inf, 0, math.nan, 0, []
        n, B = len(train), tr.batch
        batches = (n + B - 1) // B
        epochs_run, plateau_stop = 0, False
        checkpoint = out + ".torch-checkpoint"
        if resume:
            if not os.path.exists(checkpoint):
                raise MepnavError("no checkpoint to resume from (written after each epoch of a run with this --out)",
                                  checkpoint)
            state = torch.load(checkpoint, map_location="cpu")
            if state.get("identity") != self.identity():
                diff = sorted(k for k in self.identity() if state.get("identity", {}).get(k) != self.identity()[k])
                raise MepnavError(f"a checkpoint of a different run ({', '.join(diff)} differ); delete it or use "
                                  "another --out", checkpoint)
            model.load_state_dict(state["model"])
            opt.load_state_dict(state["optimizer"])
            rng.setstate(state["rng"])
            best, best_val, best_epoch = state["best"], state["best_val"], state["best_epoch"]
            prev_val, plateau, records = state["prev_val"], state["plateau"], state["records"]
            epochs_run, plateau_stop = state["epochs_run"], state["plateau_stop"]
            if self.rank == 0:
                print(f"mepnav_torch.train: resuming after epoch {epochs_run}", file=self.log)
        if self.rank == 0:
            print(f"mepnav_torch.train: {len(self.data)} samples ({len(train)} train, {len(validation)} validation), "
                  f"{sum(p.numel() for p in model.parameters())} parameters, {self.world} process(es) on "
                  f"{self.device}", file=self.log)
        for epoch in range(epochs_run + 1, tr.epochs + 1):
            if plateau_stop:
                break
            t0 = time.time()
            order = list(train)
            for i in range(n - 1, 0, -1):  # mepnav's Fisher-Yates, the same draws
                j = rng() % (i + 1)
                order[i], order[j] = order[j], order[i]
            loss_sum, last_report, seen = 0.0, time.time(), 0
            model.train()
            for b in range(batches):
                idx = order[b * B:(b + 1) * B]
                mine = idx[self.rank::self.world]
                weight = 1.0
                if not mine:  # a short last batch can leave a rank without samples: take part with weight 0
                    mine, weight = idx[:1], 0.0
                images, actions, tau, dev = (t.to(self.device) for t in self.data.batch(mine))
                sse = squared_error_sum(net, model.per_step, images, actions, tau, dev)
                loss = sse * (weight * self.world / (len(idx) * steps))
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
                batch_sse = (sse.detach() * weight).double().cpu()
                if self.world > 1:
                    dist.all_reduce(batch_sse)
                loss_sum += batch_sse.item() / (len(idx) * steps)
                seen += len(idx)
                now = time.time()
                if self.rank == 0 and (now - last_report >= 1.0 or b + 1 == batches):
                    last_report = now
                    print(f"epoch {epoch}/{tr.epochs} batch {b + 1}/{batches} loss "
                          f"{batch_sse.item() / (len(idx) * steps):.5g} {seen / (now - t0):.4g} samples/s",
                          file=self.log)
            model.eval()
            train_loss = loss_sum / batches
            val = self.evaluate(model, validation) if validation else train_loss
            seconds = time.time() - t0
            records.append((epoch, train_loss, val, seconds))
            if val < best_val:
                best_val, best_epoch = val, epoch
                best = {k: v.detach().clone().cpu() for k, v in model.state_dict().items()}
            plateau = plateau + 1 if math.isfinite(prev_val) and abs(val - prev_val) < tr.min_delta else 0
            prev_val, epochs_run = val, epoch
            plateau_stop = plateau >= tr.patience
            if self.rank == 0:
                print(f"epoch {epoch} done: train MSE {train_loss:.5g}, validation MSE {val:.5g} (constant-mean "
                      f"{constant_mse:.5g}), {seconds:.3g} s" + (", plateau: stopping" if plateau_stop else ""),
                      file=self.log)
                write_log(os.path.join(os.path.dirname(os.path.abspath(out)), "train_log.csv"), records)
                state = {"identity": self.identity(), "model": {k: v.detach().cpu() for k, v in model.state_dict().items()},
                         "optimizer": opt.state_dict(), "rng": rng.getstate(), "best": best, "best_val": best_val,
                         "best_epoch": best_epoch, "prev_val": prev_val, "plateau": plateau, "records": records,
                         "epochs_run": epochs_run, "plateau_stop": plateau_stop}
                torch.save(state, checkpoint + ".tmp")
                os.replace(checkpoint + ".tmp", checkpoint)
            if stop_after and epoch >= stop_after and not plateau_stop and epoch < tr.epochs:
                if self.rank == 0:
                    print(f"mepnav_torch.train: stopped after epoch {epoch} (--stop-after); --resume continues",
                          file=self.log)
                return model, None
            if plateau_stop:
                break
        if best is not None:
            model.load_state_dict(best)
        info = {"epochs_run": epochs_run, "best_epoch": best_epoch, "best_validation_mse": best_val,
                "constant_mean_validation_mse": constant_mse, "train_samples": len(train),
                "validation_samples": len(validation), "plateau_stop": plateau_stop, "init": init or "",
                "trainer": "mepnav_torch", "processes": self.world, "torch": torch.__version__,
                "run": {"samples": len(self.data), "seed": tr.seed, "lr": tr.lr, "batch": tr.batch,
                        "epochs": tr.epochs, "patience": tr.patience, "min_delta": tr.min_delta,
                        "val_fraction": tr.val_fraction, "val_block": tr.val_block}}
        if self.rank == 0:
            save_weights(model.cpu(), out, {"training": json.dumps(info, sort_keys=True)})
        return model, info


def write_log(path, records):
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        f.write("epoch,train_loss,validation_loss,seconds\n")
        for e, t, v, s in records:
            f.write(f"{e},{t!r},{v!r},{s:.6g}\n")
    os.replace(tmp, path)


def main(argv=None):
    p = argparse.ArgumentParser(prog="python3 -m mepnav_torch.train", description=__doc__.split("\n\n")[0])
    p.add_argument("--data", action="append", required=True, help="dataset directory (repeat for several)")
    p.add_argument("--out", required=True, help="weights file to write (safetensors, for mepnav-plan --weights)")
    p.add_argument("--config", default="", help="mepnav.yaml (network:, train:, label:, model:)")
    p.add_argument("--init", default="", help="start from these weights (mepnav- or torch-written)")
    p.add_argument("--device", default="auto", help="auto (cuda when available), cpu, cuda, cuda:N")
    p.add_argument("--threads", type=int, default=0, help="torch CPU threads per process (0: torch's default)")
    p.add_argument("--resume", action="store_true", help="continue an interrupted run exactly from OUT.torch-checkpoint")
    p.add_argument("--stop-after", type=int, default=0, metavar="K",
                   help="stop after epoch K as an interruption would (checkpoint written, --out not); for time-limited jobs")
    args = p.parse_args(argv)
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    local_rank = int(os.environ.get("LOCAL_RANK", "0"))
    if args.threads > 0:
        torch.set_num_threads(args.threads)
    want_cuda = args.device.startswith("cuda") or (args.device == "auto" and torch.cuda.is_available())
    if want_cuda:
        device = torch.device(f"cuda:{local_rank}" if args.device in ("auto", "cuda") else args.device)
        torch.cuda.set_device(device)
    else:
        device = torch.device("cpu")
    try:
        if world > 1:
            dist.init_process_group(backend="nccl" if want_cuda else "gloo")
        config = load_config(args.config)
        data = MepnavDataset(args.data, config)
        Trainer(config, data, device, rank, world).run(args.out, args.init or None, args.resume, args.stop_after)
    except MepnavError as e:
        print(f"mepnav_torch.train: {e}", file=sys.stderr)
        return 2
    finally:
        if world > 1 and dist.is_initialized():
            dist.destroy_process_group()
    return 0


if __name__ == "__main__":
    sys.exit(main())
