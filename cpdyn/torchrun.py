"""Training under torchrun: a stage's training with DistributedDataParallel.

    torchrun --nproc_per_node 2 -m cpdyn.torchrun --job build/checkpoints/ablation/torchrun.json

The job file holds the stage's entry function (``"module:function"``), its config and its folders;
``cpdyn.launch`` writes it and launches this from the stage's ``run_stage`` when ``run.nproc`` in params.yaml is
above 1. Every process joins the group (NCCL on GPUs, Gloo on CPUs) and calls ``entry(job, device)``: it loads
the data, a ``DistributedSampler`` shards each epoch, gradients are averaged over processes, and only rank 0
writes checkpoints and finished runs into the checkpoint folder; the stage then picks the finished runs up from
there exactly as it resumes an interrupted run, so the pipeline's outputs are written once, by the stage, as
without torchrun. This module imports no step: the entry names its own.
"""

from __future__ import annotations

import argparse
import importlib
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


def entry_function(name: str):
    """The function ``"module:function"`` names (a job's entry)."""
    module, _, function = name.partition(":")
    return getattr(importlib.import_module(module), function)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m cpdyn.torchrun", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--job", required=True, help="JSON file with the entry, the stage's config and its folders")
    args = ap.parse_args(argv)
    job = json.loads(Path(args.job).read_text())
    entry = entry_function(job["entry"])
    device = init_distributed()
    try:
        entry(job, device)
    finally:
        torch.distributed.destroy_process_group()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
