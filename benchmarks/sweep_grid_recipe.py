"""The grid's terms and each backbone's learning rate, chosen on the validation garments of the first fold.

    python benchmarks/sweep_grid_recipe.py [--build build] [--cells alexnet-depth,...] [--lrs 0.003,0.0003]
        [--stride 8] [--epochs 8] [--seeds 42,43,44]

Reads a finished segmentation (``--build``: ``import/videos.csv`` and ``segment/``) and trains every cell of
``--cells`` at every rate of ``--lrs`` as step 3's grid trains it (``train_classifier`` on every ``--stride``-th
frame of each training and validation drop for ``--epochs`` epochs; the rest of the recipe from
``params.yaml``: AdamW, one-cycle, augmentation, the best validation epoch), then prints its figures on every
frame of the validation garments of fold 1: cross-entropy (the score that picks the extractor), accuracy per
frame and per drop (the mean log-probability over a drop's frames), with the training FLOPs
(``torch.utils.flop_counter``) and seconds. It builds no test prediction. ``params.yaml`` holds the chosen
terms (``grid_frame_stride``, ``grid_epochs``) and rates (``lr``, ``backbone_lr``): for each backbone the rate
with the best validation accuracy, mean over its cells and both tasks (the last table); docs/study.md the tables.
With ``--seeds`` every row trains once per seed (initial weights and data order, as the grid's seeds) and the
last table gives each rate's seed mean and the seeds' standard deviation, and says whether the chosen rate's
lead over the runner-up exceeds that spread.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import numpy as np

from cpdyn import config
from cpdyn import stage_files as files
from cpdyn.ablation.grid import plan
from cpdyn.ablation.train import frame_flops, predict_frames, train_classifier, training_flops, training_subset
from cpdyn.frames import TASK_CLASSES, garment_numbers, load_videos
from cpdyn.weights import build_model


def video_accuracy(probs: np.ndarray, ids: np.ndarray, labels: np.ndarray) -> float:
    """Share of drops whose mean log-probability over their frames picks their class."""
    correct = []
    for v in dict.fromkeys(ids):
        rows = ids == v
        correct.append(np.log(np.clip(probs[rows], 1e-9, None)).mean(0).argmax() == labels[rows][0])
    return float(np.mean(correct))


def run_cell(cell: str, lr: float, params: str, build: Path, stride: int, epochs: int, seed: int | None = None) -> dict:
    backbone, _, modality = cell.rpartition("-")
    changes = {"backbones": backbone, "modalities": modality, "extractors": "all", "backbone_lr": "", "folds": "1"}
    cfg = config.load("ablation", params, {**changes, "lr": lr, "grid_frame_stride": stride, "grid_epochs": epochs})
    planned = plan(cfg, garment_numbers(build / "import" / files.VIDEOS))
    train, grid = planned.train, planned.grid
    train = dataclasses.replace(train, epochs=epochs, seed=train.seed if seed is None else seed)
    spec = dataclasses.replace(grid[0], seed=train.seed)
    data = load_videos(
        build / "import" / files.VIDEOS,
        build / "segment",
        spec.modality,
        depth_input=spec.depth_input,
        fold=spec.fold,
        val_garments=cfg.val_garments,
    )
    whole = data.subset("val")  # every frame of the held-out garments' drops, for the figures
    data = training_subset(data, 0, spec.frame_stride, spec.test_stride)
    trainset, val = data.subset("train"), data.subset("val")
    tasks = {t: len(TASK_CLASSES[t]) for t in spec.tasks}
    net = build_model(
        spec.backbone, spec.modality, tasks, spec.weights, spec.head, train.seed, spec.depth_input, spec.pool, False
    )
    x, _, _ = trainset.frames(spec.tasks)
    vx_strided, _, _ = val.frames(spec.tasks)
    flops = training_flops(frame_flops(net, x.shape[-1]), len(x), len(vx_strided), epochs)
    start = time.perf_counter()
    history = train_classifier(net, trainset, val, train, progress=False)
    seconds = time.perf_counter() - start
    vx, vlabels, vids = whole.frames(spec.tasks)
    probs = predict_frames(net, vx, train.precision)
    row = {"cell": cell, "lr": lr, "seed": train.seed, "seconds": seconds, "tflop": flops / 1e12}
    row["epoch"] = int(history[history.selected].epoch.iloc[0])
    for t in spec.tasks:
        y = vlabels[t].numpy()
        p = probs[t]
        row[f"{t}_ce"] = float(-np.log(np.clip(p[np.arange(len(y)), y], 1e-12, None)).mean())
        row[f"{t}_frame"] = float((p.argmax(1) == y).mean())
        row[f"{t}_drop"] = video_accuracy(p, vids, y)
        row[f"{t}_classes"] = int(len(np.unique(p.argmax(1))))
    print("  ", {k: round(v, 3) if isinstance(v, float) else v for k, v in row.items()}, flush=True)
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--build", default="build")
    parser.add_argument("--params", default="params.yaml")
    parser.add_argument("--cells", default="compact-depth,compact-rgb,alexnet-depth,alexnet-rgb,vgg16-depth,vgg16-rgb")
    parser.add_argument("--lrs", default="0.003,0.001,0.0003")
    parser.add_argument("--stride", type=int, default=8)
    parser.add_argument("--epochs", type=int, default=8)
    parser.add_argument("--seeds", default="", help="comma-separated training seeds (default: ablation.seed alone)")
    args = parser.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")] if args.seeds else [None]
    rows = [
        run_cell(cell, float(lr), args.params, Path(args.build), args.stride, args.epochs, seed)
        for cell in args.cells.split(",")
        for lr in args.lrs.split(",")
        for seed in seeds
    ]
    print(f"\nValidation garments of fold 1, every frame (every {args.stride}th in training, {args.epochs} epochs):\n")
    print(
        "| cell | lr | cross-entropy | shape, frame | shape, drop | weight, frame | weight, drop | classes predicted "
        "(shape / weight) | epoch kept | TFLOP | s |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for r in rows:
        print(
            f"| {r['cell']} | {r['lr']:g} (seed {r['seed']}) | {(r['shape_ce'] + r['weight_ce']) / 2:.3f} | "
            f"{100 * r['shape_frame']:.1f} | "
            f"{100 * r['shape_drop']:.0f} | {100 * r['weight_frame']:.1f} | {100 * r['weight_drop']:.0f} | "
            f"{r['shape_classes']} / {r['weight_classes']} | {r['epoch']} | {r['tflop']:.2f} | {r['seconds']:.0f} |"
        )
    rate_table(rows)


def rate_table(rows: list[dict]) -> None:
    """Each backbone's rate by the rule params.yaml follows: the best validation frame accuracy, mean over the
    backbone's cells (depth and RGB), both tasks and the seeds, as a cell's best epoch is chosen; with several
    seeds, the sd over seeds of that mean and whether the best rate's lead over the next exceeds it."""
    print(
        "\n| backbone | lr | validation accuracy, mean of cells, tasks and seeds | seed sd | cross-entropy, mean "
        "| chosen |"
    )
    print("| --- | --- | --- | --- | --- | --- |")
    backbones = dict.fromkeys(r["cell"].rpartition("-")[0] for r in rows)
    for b in backbones:
        mine = [r for r in rows if r["cell"].rpartition("-")[0] == b]
        by_lr = {lr: [r for r in mine if r["lr"] == lr] for lr in sorted({r["lr"] for r in mine}, reverse=True)}
        frame = lambda r: (r["shape_frame"] + r["weight_frame"]) / 2  # noqa: E731
        per_seed = {  # per rate: each seed's mean over the backbone's cells and both tasks
            lr: [np.mean([frame(r) for r in rs if r["seed"] == s]) for s in dict.fromkeys(r["seed"] for r in rs)]
            for lr, rs in by_lr.items()
        }
        acc = {lr: float(np.mean(v)) for lr, v in per_seed.items()}
        sd = {lr: float(np.std(v, ddof=1)) if len(v) > 1 else float("nan") for lr, v in per_seed.items()}
        ce = {lr: np.mean([(r["shape_ce"] + r["weight_ce"]) / 2 for r in rs]) for lr, rs in by_lr.items()}
        ranked = sorted(acc, key=acc.get, reverse=True)
        best = ranked[0]
        lead = acc[best] - acc[ranked[1]] if len(ranked) > 1 else float("nan")
        clear = lead > max(sd[best], sd[ranked[1]]) if len(ranked) > 1 and np.isfinite(sd[best]) else None
        for lr in by_lr:
            chosen = ""
            if lr == best:
                chosen = "**yes**" + (
                    "" if clear is None else f" (lead {100 * lead:.1f}: {'above' if clear else 'within'} the seed sd)"
                )
            print(f"| {b} | {lr:g} | {100 * acc[lr]:.1f} | {100 * sd[lr]:.1f} | {ce[lr]:.3f} | {chosen} |")


if __name__ == "__main__":
    main()
