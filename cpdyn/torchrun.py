"""Training under torchrun: the ablation grid or the LSTMs with DistributedDataParallel.

    torchrun --nproc_per_node 2 -m cpdyn.torchrun ablation --config run.json
    torchrun --nproc_per_node 4 -m cpdyn.torchrun lstm --config run.json

``run.json`` holds the stage's config and folders (``cpdyn.launch`` writes it and launches this from the
stage's ``run_stage`` when ``run.nproc`` in params.yaml is above 1). Every process loads the data, a
``DistributedSampler`` shards each epoch, gradients are averaged over processes (NCCL on GPUs, Gloo on
CPUs), and only rank 0 writes checkpoints and finished runs into the checkpoint folder; the stage then picks
the finished runs up from there exactly as it resumes an interrupted run, so the pipeline's outputs are
written once, by the stage, as without torchrun.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

import torch


def init_distributed() -> torch.device:
    """Join torchrun's process group: NCCL with one GPU per process, or Gloo on CPUs."""
    if torch.cuda.is_available():
        local = int(os.environ.get("LOCAL_RANK", 0))
        torch.cuda.set_device(local)
        torch.distributed.init_process_group("nccl")
        return torch.device("cuda", local)
    torch.distributed.init_process_group("gloo")
    threads = max(1, (os.cpu_count() or 1) // int(os.environ.get("LOCAL_WORLD_SIZE", 1)))
    torch.set_num_threads(threads)
    return torch.device("cpu")


def train_ablation(job: dict, device: torch.device) -> None:
    from cpdyn import ablation as ab
    from cpdyn.config import build

    cfg = build("ablation", job["config"])
    ab.train_cells(cfg, ab.plan(cfg), **job["paths"], progress="console", device=str(device))


def train_lstms(job: dict, device: torch.device) -> None:
    from cpdyn import lstm_stage
    from cpdyn.config import build

    lstm_stage.train_folds(
        build("lstm", job["config"]), **job["paths"], progress="console", device=str(device), fold_processes=1
    )
    torch.distributed.barrier()


STAGES = {"ablation": train_ablation, "lstm": train_lstms}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m cpdyn.torchrun", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("stage", choices=tuple(STAGES))
    ap.add_argument("--config", required=True, help="JSON file with the stage's config and folders")
    args = ap.parse_args(argv)
    cfg = json.loads(Path(args.config).read_text())
    device = init_distributed()
    try:
        STAGES[args.stage](cfg, device)
    finally:
        torch.distributed.destroy_process_group()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
