"""How far a grid cell moves on another CPU, against how far it moves with another seed.

    python benchmarks/bench_cpu_rounding.py [--cells compact-depth,resnet18-depth,resnet18-rgb] [--cap default]

Another CPU runs other vector kernels (AVX-512 against AVX2), which round differently. This script stands in
for one on a single machine: it trains fold 1's grid cells, each with the first seed of the default profile
(``params.yaml``: the grid's terms, ``ablation.seed``), twice from scratch through step 3's own ``run_config``,
once as the pipeline runs and once in a process whose kernels are capped at a lower instruction set
(``ATEN_CPU_CAPABILITY`` for ATen's kernels and ``ONEDNN_MAX_CPU_ISA`` for oneDNN's convolutions: ``--cap
default`` is ATen's plain C++ kernels and oneDNN's SSE4.1 path, below this machine's AVX2, the cap that changes
something on every x86 CPU). It prints, per cell and task, the class-average accuracy on the unseen garments
of both runs, the difference, and the seed standard deviation of the committed grid (``reports/ablation_grid.json``,
the same cell over ``ablation.seeds`` seeds): a difference of the size of the seed sd means that another CPU
gives another draw of the training noise, not another answer. It needs the default pipeline's step 1 and 2
outputs (``build/import``, ``build/segment``: ``dvc repro segment``).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
CAPS = {
    "default": {"ATEN_CPU_CAPABILITY": "default", "ONEDNN_MAX_CPU_ISA": "SSE41"},
    "avx2": {"ATEN_CPU_CAPABILITY": "avx2", "ONEDNN_MAX_CPU_ISA": "AVX2", "MKL_CBWR": "AVX2"},
}


def train(cells: list[str], out: Path) -> None:
    """Train each of ``cells`` (backbone-modality) on fold 1 on the grid's terms with the first seed; write the
    class-average test accuracy per cell and task, and the torch CPU capability used, to ``out``."""
    import dataclasses

    import torch

    from cpdyn import config
    from cpdyn.ablation.grid import cell_train_config, plan
    from cpdyn.ablation.train import run_config
    from cpdyn.frames import garment_numbers
    from cpdyn.metrics import accuracy_row

    abl = config.load("ablation", REPO / "params.yaml")
    planned = plan(abl, garment_numbers(REPO / "build/import/videos.csv"))
    train, grid = planned.train, planned.grid
    screen = dataclasses.replace(train, epochs=abl.grid_epochs)
    rates = planned.backbone_lr
    results = {"capability": torch.backends.cpu.get_cpu_capability(), "cells": {}}
    for spec in grid:
        name = f"{spec.backbone}-{spec.modality}"
        if name not in cells or spec.seed != abl.seed:
            continue
        start = time.perf_counter()
        r = run_config(
            spec,
            cell_train_config(screen, spec.backbone, rates),
            videos_csv=REPO / "build/import/videos.csv",
            segment_dir=REPO / "build/segment",
            val_garments=abl.val_garments,
            checkpoint_dir=None,
            keep_model=False,
            device="cpu",
            progress=False,
        )
        results["cells"][name] = {
            "seconds": time.perf_counter() - start,
            **{t: accuracy_row(r.confusion[t])[-1] / 100 for t in spec.tasks},
        }
    out.write_text(json.dumps(results))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cells", default="compact-depth,resnet18-depth,resnet18-rgb")
    parser.add_argument("--cap", choices=sorted(CAPS), default="default")
    parser.add_argument("--worker", type=Path, help=argparse.SUPPRESS)
    args = parser.parse_args()
    cells = args.cells.split(",")
    if args.worker:
        return train(cells, args.worker)
    grid = json.loads((REPO / "reports/ablation_grid.json").read_text())["grid"]
    runs = {}
    with tempfile.TemporaryDirectory() as tmp:
        for label, env in (("as run", {}), (f"capped ({args.cap})", CAPS[args.cap])):
            out = Path(tmp) / "out.json"
            cmd = [sys.executable, __file__, "--cells", args.cells, "--cap", args.cap, "--worker", str(out)]
            subprocess.run(cmd, check=True, env={**os.environ, **env}, cwd=REPO)
            runs[label] = json.loads(out.read_text())
    plain, capped = runs.values()
    print(f"kernels: as run {plain['capability']}, capped {capped['capability']} (oneDNN capped alike)")
    print(
        "| cell | task | committed (first seed) | as run | capped | difference | seed sd (committed grid) "
        "| abs(difference) / seed sd |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for cell in cells:
        for task in ("shape", "weight"):
            a, b = plain["cells"][cell][task], capped["cells"][cell][task]
            m = grid[cell][task]
            sd, committed = m["class_avg_acc_sd"], m["class_avg_acc_by_seed"][0]
            ratio = f"{abs(a - b) / sd:.2f}" if sd else "n/a"
            print(
                f"| {cell} | {task} | {100 * committed:.1f} | {100 * a:.1f} | {100 * b:.1f} | {100 * (b - a):+.1f} "
                f"| {100 * sd:.1f} | {ratio} |"
            )
    seconds = {k: sum(c["seconds"] for c in r["cells"].values()) for k, r in runs.items()}
    print("training seconds: " + ", ".join(f"{k} {v:.0f}" for k, v in seconds.items()))


if __name__ == "__main__":
    main()
