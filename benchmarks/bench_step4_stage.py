"""Step 4's stage part by part: the folds in worker processes, then the notebook's process reading them back.

    python benchmarks/bench_step4_stage.py [--processes 2]

Trains every fold of the default run (``build/``: ``dvc repro ablation`` first) as step 4 does (``dynamics.run``:
``run.fold_processes`` worker processes of one thread each, into a temporary checkpoint folder), then reads each
fold back in this process twice, side by side: with the feature maps its worker handed back (what the stage
does) and computing them again (what it did before). Prints the seconds of each part, and whether the two
read-backs hold the same feature maps, bit for bit.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import torch

REPO = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--processes", type=int, default=2, help="worker processes (run.fold_processes)")
    args = parser.parse_args()
    from cpdyn import config
    from cpdyn import stage_files as files
    from cpdyn.dynamics.run import train_in_workers
    from cpdyn.dynamics.train import THREADS, torch_threads, train_stage

    cfg = config.load("lstm", REPO / "params.yaml")
    ablation_dir = REPO / "build/ablation"
    with tempfile.TemporaryDirectory() as tmp, torch_threads(THREADS):
        jobs = {
            fold: {
                "videos_csv": REPO / "build/import/videos.csv",
                "segment_dir": REPO / "build/segment",
                "ablation_dir": files.fold_dir(ablation_dir, fold),
                "checkpoint_dir": files.fold_dir(Path(tmp), fold),
            }
            for fold in files.read_folds(ablation_dir)
        }
        start = time.perf_counter()
        handed = train_in_workers(cfg, list(jobs.values()), args.processes, progress=False)
        seconds = {f"{len(jobs)} folds in {args.processes} worker processes": time.perf_counter() - start}
        reads = {}
        for name, given in (("handed back", handed), ("computed again", [None] * len(jobs))):
            start = time.perf_counter()
            reads[name] = [
                train_stage(**job, cfg=cfg, progress=False, device="cpu", feature_caches=maps)
                for job, maps in zip(jobs.values(), given, strict=True)
            ]
            seconds[f"reading the folds back, feature maps {name}"] = time.perf_counter() - start
    same = all(
        torch.equal(maps, b[task].cache[split][video])
        for a, b in zip(reads["handed back"], reads["computed again"], strict=True)
        for task in a
        for split, videos in a[task].cache.items()
        for video, maps in videos.items()
    )
    print(f"step 4, {len(jobs)} folds ({', '.join(cfg.model_list())}; {cfg.seeds} seeds), {THREADS} thread a model")
    print("| part | seconds |")
    print("| --- | --- |")
    for name, s in seconds.items():
        print(f"| {name} | {s:.1f} |")
    print(f"the two read-backs' feature maps bit-identical: {same}")


if __name__ == "__main__":
    main()
