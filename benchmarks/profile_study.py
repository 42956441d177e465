"""Where stages 3 and 4 spend their time, per cell, against what the machine could do.

    python benchmarks/profile_study.py [--build build] [--batches 6]
    python benchmarks/profile_study.py --flops     # stage 3's FLOPs on every fold, no timing

Reads a finished default run (``build/``: the imported videos, the segmented frames, step 3's split) and,
for every cell of the ablation grid of ``params.yaml`` (the selected extractor at its frame stride, the
others at theirs), times with the cell's own network, batch size, precision and augmentation:

* data loading (``load_videos`` and the frame stride), once per cell;
* per training batch: augmentation, forward, backward and the optimiser step (median of ``--batches``
  batches after one warm-up batch), scaled by the cell's batches per epoch and epochs;
* validation per epoch and the test evaluation (every test frame), each timed once;
* the forward FLOPs per frame (``torch.utils.flop_counter``) and, from them, the training rate in GFLOP/s
  (forward + backward counted as 3x forward), beside the machine's measured bf16 / fp32 matmul rate.

For stage 4: the feature cache (every frame of every video once), the paper's LSTM per batch of windows
(forward + backward + step) and its validation, and the sequence and motion models' training. The figures
are estimates of one run's stage from a few batches: their sum sits within a few percent of the stage's
wall time when the machine is steady; compare shares and rates, not absolute seconds, across days.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import time
from pathlib import Path

import numpy as np
import torch

from cpdyn import config
from cpdyn import stage_files as files
from cpdyn.ablation.grid import RunSpec, fold_runs, plan
from cpdyn.ablation.train import frame_loss, make_optimiser, predict_frames, training_subset
from cpdyn.augment import Augment, augment_batch, batch_generator
from cpdyn.dynamics import feature_cache as fc
from cpdyn.dynamics import train as dy
from cpdyn.frames import garment_numbers, load_videos
from cpdyn.labels import TASK_CLASSES
from cpdyn.training import autocast
from cpdyn.weights import build_model


def _timed(fn, repeat: int = 1) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def matmul_rate(dtype: torch.dtype, n: int = 1024, repeat: int = 5) -> float:
    """GFLOP/s of an ``n`` x ``n`` matrix product in ``dtype`` on this machine (all threads)."""
    a, b = torch.randn(n, n).to(dtype), torch.randn(n, n).to(dtype)
    a @ b
    return 2 * n**3 / _timed(lambda: a @ b, repeat) / 1e9


def forward_flops(net, x: torch.Tensor) -> int:
    from torch.utils.flop_counter import FlopCounterMode

    counter = FlopCounterMode(display=False)
    with counter, torch.no_grad():
        net(x)
    return counter.get_total_flops()


def cell_videos(spec: RunSpec, val_garments: int, build: Path):
    """The videos of ``spec``'s fold as its run trains on them: its split, training drops and frame strides."""
    data = load_videos(
        build / "import" / files.VIDEOS,
        build / "segment",
        spec.modality,
        depth_input=spec.depth_input,
        fold=spec.fold,
        val_garments=val_garments,
    )
    return training_subset(data, spec.train_drops, spec.frame_stride, spec.test_stride)


def profile_cell(spec: RunSpec, cfg, val_garments: int, build: Path, batches: int) -> dict:
    t0 = time.perf_counter()
    data = cell_videos(spec, val_garments, build)
    test = data.subset("test")
    train, val = data.subset("train"), data.subset("val")
    x, labels, _ = train.frames(spec.tasks)
    vx, vlabels, _ = val.frames(spec.tasks)
    tx, _, _ = test.frames(spec.tasks)
    x = x.contiguous(memory_format=torch.channels_last)
    load_s = time.perf_counter() - t0
    tasks = {t: len(TASK_CLASSES[t]) for t in spec.tasks}
    net = build_model(
        spec.backbone,
        spec.modality,
        tasks,
        spec.weights,
        spec.head,
        seed=cfg.seed,
        depth_input=spec.depth_input,
        pool=spec.pool,
    )
    net.to(memory_format=torch.channels_last)
    optimiser = make_optimiser([p for p in net.parameters() if p.requires_grad], cfg)
    augment = Augment(cfg.augment_rotate_deg, cfg.augment_flip, cfg.augment_scale, cfg.augment_depth_noise)
    parts = {"augmentation": [], "forward": [], "backward": [], "optimiser": []}
    net.train()
    for b in range(batches + 1):
        idx = torch.randint(0, len(x), (min(cfg.batch_size, len(x)),), generator=torch.Generator().manual_seed(b))
        xb = x[idx]
        t = time.perf_counter()
        if augment.active:
            xb = augment_batch(xb, augment, batch_generator(cfg.seed, 1, b), spec.modality == "depth")
        t_aug = time.perf_counter()
        with autocast(cfg.precision, torch.device("cpu")):
            logits = net(xb)
        loss = frame_loss(logits, {k: labels[k][idx] for k in spec.tasks})
        t_fwd = time.perf_counter()
        optimiser.zero_grad(set_to_none=True)
        loss.backward()
        t_bwd = time.perf_counter()
        optimiser.step()
        t_opt = time.perf_counter()
        if b:  # the first batch warms the kernels up
            for name, dt in zip(parts, (t_aug - t, t_fwd - t_aug, t_bwd - t_fwd, t_opt - t_bwd), strict=True):
                parts[name].append(dt)
    per_batch = {k: statistics.median(v) for k, v in parts.items()}
    steps = cfg.epochs * int(np.ceil(len(x) / cfg.batch_size))
    val_s = _timed(lambda: predict_frames(net, vx, cfg.precision))
    test_s = _timed(lambda: predict_frames(net, tx, cfg.precision))
    flops = forward_flops(net.eval(), x[:1])
    train_s = steps * sum(per_batch.values())
    return {
        "cell": spec.name,
        "frames": len(x),
        "steps": steps,
        "load": load_s,
        **{k: steps * v for k, v in per_batch.items()},
        "validation": cfg.epochs * val_s,
        "test": test_s,
        "total": load_s + train_s + cfg.epochs * val_s + test_s,
        "gflop_per_frame": flops / 1e9,
        "train_gflops": 3
        * flops
        * min(cfg.batch_size, len(x))
        / sum(v for k, v in per_batch.items() if k in ("forward", "backward"))
        / 1e9,
    }


def profile_stage4(build: Path, lstm_cfg, batches: int) -> list[tuple[str, float]]:
    rows = []
    fold_dir = files.fold_dir(build / "ablation", files.read_folds(build / "ablation")[0])
    for task, (net, _) in fc.load_extractors(fold_dir).items():
        fc.freeze(net)
        data = fc.extractor_videos(net, build / "import" / files.VIDEOS, build / "segment", fold_dir / files.SPLIT)
        t0 = time.perf_counter()
        cache = {
            s: fc.cache_features(net, data.subset(s), lstm_cfg.precision, progress=False) for s in ("train", "val")
        }
        rows.append((f"{task}: feature cache (train + val videos, every frame)", time.perf_counter() - t0))
        t0 = time.perf_counter()
        cfg1 = config.LstmConfig(**{**lstm_cfg.__dict__, "epochs": 1})
        dy.train_lstm(
            net,
            task,
            data.subset("train"),
            data.subset("val"),
            cfg1,
            None,
            {},
            False,
            train_cache=cache["train"],
            val_cache=cache["val"],
        )
        rows.append(
            (
                f"{task}: paper's LSTM, {lstm_cfg.epochs} epochs (1 epoch timed, x{lstm_cfg.epochs})",
                (time.perf_counter() - t0) * lstm_cfg.epochs,
            )
        )
        for kind in [k for k in lstm_cfg.model_list() if k != "paper"]:
            t0 = time.perf_counter()
            one_kind = config.LstmConfig(**{**lstm_cfg.__dict__, "models": f"paper,{kind}"})
            dy.train_motion_models(task, data, cache, one_kind, None, {}, progress=False)
            rows.append((f"{task}: {kind} model, {lstm_cfg.sequence_epochs} epochs", time.perf_counter() - t0))
    return rows


def flop_budget(abl, build: Path) -> None:
    """Stage 3's FLOPs on every fold as the default run spends them: per run (the grid's cells, the extractor's
    runs on the other folds, the learning curve's) the forward FLOPs per frame times the
    frames it trains on (x 3: forward and backward) and evaluates on (validation every epoch, the test once)."""
    import dataclasses

    planned = plan(abl, garment_numbers(build / "import" / files.VIDEOS))
    folds, grid = planned.folds, planned.grid
    grid_file = build.parent / "reports" / "ablation_grid.json"
    selected = tuple(json.loads(grid_file.read_text())["selected"].rsplit("-", 1)) if grid_file.is_file() else None
    runs = [(s, abl.grid_epochs, "grid") for s in grid]
    if selected:  # the grid's cell is the first fold's extractor where the terms are the same
        same = (abl.frame_stride, abl.epochs) == (abl.grid_frame_stride, abl.grid_epochs)
        extractor_folds = folds[1:] if same else folds
        runs += [(s, abl.epochs, "extractor") for s in fold_runs(grid, [selected], extractor_folds, abl.frame_stride)]
        first = fold_runs(grid, [selected], folds[:1], abl.frame_stride)
        for n in planned.learning_curve:
            runs += [(dataclasses.replace(s, train_drops=n), abl.epochs, "learning curve") for s in first]
    print("| run | role | train frames | epochs | GFLOP/frame (fwd) | TFLOP |\n| --- | --- | --- | --- | --- | --- |")
    total = 0.0
    for spec, epochs, role in runs:
        data = cell_videos(spec, abl.val_garments, build)
        n = {s: sum(len(data.inputs[v]) for v in data.subset(s).videos.video_id) for s in ("train", "val", "test")}
        net = build_model(
            spec.backbone,
            spec.modality,
            {t: len(TASK_CLASSES[t]) for t in spec.tasks},
            "none",
            spec.head,
            seed=0,
            pool=spec.pool,
            depth_input=spec.depth_input,
        )
        per = forward_flops(net, next(iter(data.inputs.values()))[:1]) / 1e9
        tflop = per * (3 * n["train"] * epochs + n["val"] * epochs + n["test"]) / 1e3  # test: its sample's frames
        total += tflop
        print(f"| {spec.name} | {role} | {n['train']} | {epochs} | {per:.3f} | {tflop:.2f} |", flush=True)
    print(f"| all of stage 3 | | | | | {total:.1f} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--build", default="build")
    parser.add_argument("--params", default="params.yaml")
    parser.add_argument("--batches", type=int, default=6)
    parser.add_argument("--grid", default="reports/ablation_grid.json", help="step 3's grid file: its extractor")
    parser.add_argument("--stages", default="3,4", help="which stages to profile: 3, 4 or 3,4")
    parser.add_argument("--flops", action="store_true", help="print stage 3's FLOP budget on every fold, no timing")
    args = parser.parse_args()
    stages = set(args.stages.split(","))
    build = Path(args.build)
    abl = config.load("ablation", args.params)
    if args.flops:
        flop_budget(abl, build)
        return
    planned = plan(abl, garment_numbers(build / "import" / files.VIDEOS))
    train_cfg, folds, specs = planned.train, planned.folds, planned.grid
    specs = [s for s in specs if s.seed == abl.seed]  # one seed of each cell: the seeds cost alike
    grid_file = Path(args.grid)
    extractor = []
    if grid_file.is_file():  # the extractor step 3 chose, on the first fold, beside the grid's cells
        selected = tuple(json.loads(grid_file.read_text())["selected"].rsplit("-", 1))
        extractor = fold_runs(specs, [selected], folds[:1], abl.frame_stride)
    print(
        f"torch {torch.__version__}, {torch.get_num_threads()} threads; matmul 1024^3: "
        f"fp32 {matmul_rate(torch.float32):.0f} GFLOP/s, bf16 {matmul_rate(torch.bfloat16):.0f} GFLOP/s\n"
    )
    if "3" in stages:  # the grid's cells train grid_epochs, the extractor epochs
        profile_stage3(build, abl, dataclasses.replace(train_cfg, epochs=abl.grid_epochs), specs, args.batches)
        if extractor:
            profile_stage3(build, abl, train_cfg, extractor, args.batches)
    if "4" in stages:
        print("Stage 4: seconds")
        print("| part | seconds |\n| --- | --- |")
        for name, s in profile_stage4(build, config.load("lstm", args.params), args.batches):
            print(f"| {name} | {s:.1f} |", flush=True)


def profile_stage3(build: Path, abl, train_cfg, specs, batches: int) -> None:
    cols = ["load", "augmentation", "forward", "backward", "optimiser", "validation", "test"]
    print(
        f"Stage 3, per cell: seconds of one run ({train_cfg.epochs} epochs, batch {train_cfg.batch_size}, "
        f"{train_cfg.precision}), estimated from {batches} batches"
    )
    print("| cell | train frames | steps | " + " | ".join(cols) + " | total | GFLOP/frame (fwd) | training GFLOP/s |")
    print("|" + " --- |" * (len(cols) + 6))
    grand = 0.0
    for spec in specs:
        r = profile_cell(spec, train_cfg, abl.val_garments, build, batches)
        grand += r["total"]
        cells = " | ".join(f"{r[c]:.1f}" for c in cols)
        print(
            f"| {r['cell']} | {r['frames']} | {r['steps']} | {cells} | {r['total']:.1f} | "
            f"{r['gflop_per_frame']:.3f} | {r['train_gflops']:.0f} |",
            flush=True,
        )
    print(f"\nStage 3 grid (without the learning curve), estimated: {grand:.0f} s\n")


if __name__ == "__main__":
    main()
