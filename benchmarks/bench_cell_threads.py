"""Two grid cells one after another on every thread, or side by side at one thread each: time and numerics.

    python benchmarks/bench_cell_threads.py [--cells alexnet-depth,resnet18-depth] [--batches 8]

Each cell trains one epoch of ``--batches`` batches with the default profile's recipe (``params.yaml``
ablation: its batch size, head, pooling, augmentation, optimiser, precision) through step 3's own
``train_one_epoch``, on seeded random frames of the default input size (the numerics, not the accuracy,
are the point). "one after another" runs each cell in its own process with every core's thread; "side
by side" runs all cells at once, one process and one thread each. The script prints both wall times,
their ratio, and whether each cell's trained weights are bit-identical between the two: torch's CPU
kernels split a reduction differently for another thread count, so a cell trained at one thread is a
different run (another rounding), not the same one faster.
"""

from __future__ import annotations

import argparse
import hashlib
import multiprocessing
import os
import time

import torch


def train_cell(backbone: str, modality: str, threads: int, batches: int, params: str) -> dict:
    """One epoch of ``batches`` batches of one cell at ``threads`` threads: start and end times, the weights' hash
    after the epoch and before it (``initial``)."""
    torch.set_num_threads(threads)
    from cpdyn import config
    from cpdyn.ablation.grid import train_config
    from cpdyn.ablation.train import make_optimiser, train_one_epoch
    from cpdyn.augment import Augment
    from cpdyn.labels import TASK_CLASSES
    from cpdyn.params_schema import parse_pool
    from cpdyn.weights import build_model

    abl = config.load("ablation", params)
    cfg = train_config(abl)
    side = config.load("segment", params).input_px
    tasks = {t: len(TASK_CLASSES[t]) for t in ("shape", "weight")}
    net = build_model(
        backbone,
        modality,
        tasks,
        "none",
        abl.head,
        seed=cfg.seed,
        depth_input=abl.depth_input,
        pool=parse_pool(abl.pool),
    ).to(memory_format=torch.channels_last)
    g = torch.Generator().manual_seed(cfg.seed)
    n = batches * cfg.batch_size
    x = torch.rand(n, 1 if modality == "depth" else 3, side, side, generator=g)
    x = x.contiguous(memory_format=torch.channels_last)
    labels = {t: torch.randint(0, k, (n,), generator=g) for t, k in tasks.items()}
    optimiser = make_optimiser([p for p in net.parameters() if p.requires_grad], cfg)
    augment = Augment(cfg.augment_rotate_deg, cfg.augment_flip, cfg.augment_scale, cfg.augment_depth_noise)

    def weights_hash() -> str:
        digest = hashlib.sha256()
        for value in net.state_dict().values():
            digest.update(value.detach().contiguous().numpy().tobytes())
        return digest.hexdigest()[:16]

    initial = weights_hash()
    start = time.time()
    train_one_epoch(net, net, optimiser, x, labels, cfg=cfg, augment=augment, epoch=1, progress=False)
    end = time.time()
    return {"start": start, "end": end, "weights": weights_hash(), "initial": initial}


def run(cells: list[tuple[str, str]], batches: int, params: str, cores: int) -> dict:
    """Both schemes: wall seconds and per-cell weight hashes of each."""
    ctx = multiprocessing.get_context("spawn")
    one_after_another = []
    for backbone, modality in cells:
        with ctx.Pool(1) as pool:
            one_after_another.append(pool.apply(train_cell, (backbone, modality, cores, batches, params)))
    with ctx.Pool(len(cells)) as pool:
        side_by_side = pool.starmap(train_cell, [(b, m, 1, batches, params) for b, m in cells])
    return {
        "one_after_another_s": sum(r["end"] - r["start"] for r in one_after_another),
        "side_by_side_s": max(r["end"] for r in side_by_side) - min(r["start"] for r in side_by_side),
        "identical": [a["weights"] == b["weights"] for a, b in zip(one_after_another, side_by_side, strict=True)],
    }


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cells", default="alexnet-depth,resnet18-depth", help="backbone-modality, comma-separated")
    ap.add_argument("--batches", type=int, default=8)
    ap.add_argument("--params", default="params.yaml")
    args = ap.parse_args(argv)
    cells = [tuple(c.split("-")) for c in args.cells.split(",")]
    cores = os.cpu_count() or 1
    out = run(cells, args.batches, args.params, cores)
    print(f"{len(cells)} cells, {args.batches} batches each, {cores} cores, torch {torch.__version__}")
    print("| scheme | wall | weights bit-identical to one after another |\n| --- | --- | --- |")
    print(f"| one after another, {cores} threads each | {out['one_after_another_s']:.1f} s | |")
    same = ", ".join(f"{'-'.join(c)}: {'yes' if s else 'no'}" for c, s in zip(cells, out["identical"], strict=True))
    print(f"| side by side, 1 thread each | {out['side_by_side_s']:.1f} s | {same} |")
    print(f"speed-up {out['one_after_another_s'] / out['side_by_side_s']:.2f}x")


if __name__ == "__main__":
    main()
