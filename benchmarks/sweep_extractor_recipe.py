"""Step 3's recipe, chosen on the validation garments: whole training garments that no network trains on.

    python benchmarks/sweep_extractor_recipe.py [--build build] [--folds 1,2] [--rows default,stride4,...]

Reads a finished segmentation (``--build``: ``import/videos.csv`` and ``segment/``) and, for every row of
``ROWS`` (a name and the ``ablation:`` values it changes from ``params.yaml``), trains the row's cell on each
fold of ``--folds`` as step 3 does (``train_classifier``: the same split, augmentation, schedule and best
epoch) and prints its accuracy on the validation garments of that fold, per frame and per drop (the mean
log-probability over the drop's frames), with the training FLOPs (``torch.utils.flop_counter``) and seconds
each took. It never reads the test garments: it builds no test prediction. ``params.yaml`` holds the
chosen row; docs/study.md its table.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch
from torch.utils.flop_counter import FlopCounterMode

from cpdyn import config
from cpdyn import stage_files as files
from cpdyn.ablation.grid import fold_runs, plan
from cpdyn.ablation.train import predict_frames, train_classifier, training_subset
from cpdyn.frames import TASK_CLASSES, garment_numbers, load_videos
from cpdyn.weights import build_model

# name -> the ablation: values of the row (the rest from params.yaml); every row names its frames, epochs and
# optimiser, so that the table does not move when params.yaml does. BASE: the compact CNN on depth, AdamW
# with a one-cycle schedule to lr 3e-3, every 2nd frame, 10 epochs, augmented.
BASE = {
    "backbones": "compact",
    "modalities": "depth",
    "optimiser": "adamw",
    "lr": 0.003,
    "weight_decay": 0.05,
    "schedule": "onecycle",
    "frame_stride": 2,
    "epochs": 10,
}
ROWS = {
    "base": {},
    "adam-constant": {"optimiser": "adam", "lr": 0.0003, "weight_decay": 0.0, "schedule": "constant"},
    "stride4": {"frame_stride": 4},
    "epochs20": {"epochs": 20},
    "no-augment": {"augment_rotate_deg": 0, "augment_flip": False, "augment_scale": 0, "augment_depth_noise": 0},
    "wide": {"backbones": "compact-wide"},
    "rgb": {"modalities": "rgb"},
    "stride4-epochs20": {"frame_stride": 4, "epochs": 20},
    "stride4-epochs30": {"frame_stride": 4, "epochs": 30},
    "alexnet-adam-constant": {
        "backbones": "alexnet",
        "optimiser": "adam",
        "lr": 0.0003,
        "weight_decay": 0.0,
        "schedule": "constant",
    },
}


def train_flops(net, x: torch.Tensor, batch: int) -> float:
    """Forward FLOPs of one frame times 3 (forward and backward)."""
    net.eval()
    with FlopCounterMode(display=False) as counter, torch.no_grad():
        net(x[:1])
    return 3.0 * counter.get_total_flops()


def video_accuracy(probs: dict[str, np.ndarray], ids: np.ndarray, labels: np.ndarray) -> float:
    """Share of drops whose mean log-probability over their frames picks their class."""
    correct = []
    for v in dict.fromkeys(ids):
        rows = ids == v
        correct.append(np.log(np.clip(probs[rows], 1e-9, None)).mean(0).argmax() == labels[rows][0])
    return float(np.mean(correct))


def run_row(name: str, changes: dict, params: str, build: Path, folds: list[int]) -> list[dict]:
    changes = {**BASE, **changes}
    changes["extractors"] = changes["backbones"]
    cfg = config.load("ablation", params, {**changes, "folds": ",".join(map(str, folds))})
    planned = plan(cfg, garment_numbers(build / "import" / files.VIDEOS))
    train, grid = planned.train, planned.grid
    out = []
    # the row's cell as the extractor trains (every frame_stride-th frame of each drop): the grid's first cell
    for spec in fold_runs(grid, [(grid[0].backbone, grid[0].modality)], folds, cfg.frame_stride):
        fold = spec.fold
        data = load_videos(
            build / "import" / files.VIDEOS,
            build / "segment",
            spec.modality,
            depth_input=spec.depth_input,
            fold=fold,
            val_garments=cfg.val_garments,
        )
        # validation on every frame for the per-drop figure (the held-out garments' whole drops), training on
        # the row's frames
        whole = data.subset("val")
        data = training_subset(data, spec.train_drops, spec.frame_stride, 1)
        trainset, val = data.subset("train"), data.subset("val")
        tasks = {t: len(TASK_CLASSES[t]) for t in spec.tasks}
        net = build_model(
            spec.backbone, spec.modality, tasks, spec.weights, spec.head, train.seed, spec.depth_input, spec.pool, False
        )
        x, _, _ = trainset.frames(spec.tasks)
        flops = train_flops(net, x, train.batch_size) * len(x) * train.epochs
        t0 = time.perf_counter()
        history = train_classifier(net, trainset, val, train, progress=False)
        seconds = time.perf_counter() - t0
        vx, vlabels, vids = whole.frames(spec.tasks)
        probs = predict_frames(net, vx, train.precision)
        row = {
            "row": name,
            "cell": f"{spec.backbone}-{spec.modality}",
            "fold": fold,
            "seconds": seconds,
            "tflop": flops / 1e12,
            "epoch": int(history[history.selected].epoch.iloc[0]),
        }
        for t in spec.tasks:
            y = vlabels[t].numpy()
            row[f"{t}_frame"] = float((probs[t].argmax(1) == y).mean())
            row[f"{t}_drop"] = video_accuracy(probs[t], vids, y)
        out.append(row)
        print("  ", {k: round(v, 3) if isinstance(v, float) else v for k, v in row.items()}, flush=True)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--build", default="build")
    parser.add_argument("--params", default="params.yaml")
    parser.add_argument("--folds", default="1,2")
    parser.add_argument("--rows", default=",".join(r for r in ROWS if not r.startswith("alexnet")))
    args = parser.parse_args()
    folds = [int(f) for f in args.folds.split(",")]
    rows = []
    for name in args.rows.split(","):
        rows += run_row(name, ROWS[name], args.params, Path(args.build), folds)
    print(f"\nValidation garments of folds {args.folds} (mean over folds; per frame and per drop):\n")
    print("| row | cell | shape, frame | shape, drop | weight, frame | weight, drop | epoch kept | TFLOP | s |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for name in dict.fromkeys(r["row"] for r in rows):
        mine = [r for r in rows if r["row"] == name]
        mean = {k: np.mean([r[k] for r in mine]) for k in mine[0] if k not in ("row", "cell", "fold")}
        print(
            f"| {name} | {mine[0]['cell']} | {100 * mean['shape_frame']:.1f} | {100 * mean['shape_drop']:.1f} | "
            f"{100 * mean['weight_frame']:.1f} | {100 * mean['weight_drop']:.1f} | {mean['epoch']:.1f} | "
            f"{mean['tflop']:.2f} | {mean['seconds']:.0f} |"
        )


if __name__ == "__main__":
    main()
