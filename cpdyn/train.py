"""Training under torchrun: the ablation grid or the LSTMs with DistributedDataParallel.

    torchrun --nproc_per_node 2 -m cpdyn.train ablation --config run.json
    torchrun --nproc_per_node 4 -m cpdyn.train lstm --config run.json

``run.json`` holds the stage notebook's parameters (the notebooks write it and launch this when
their ``nproc`` parameter is above 1). Every process loads the data, a ``DistributedSampler``
shards each epoch, gradients are averaged over processes (NCCL on GPUs, Gloo on CPUs), and only
rank 0 writes checkpoints and finished runs into the checkpoint folder; the notebook then picks
the finished runs up from there exactly as it resumes an interrupted run, so the pipeline's
outputs are written once, by the notebook, as without torchrun.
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


def train_ablation(cfg: dict, device: torch.device) -> None:
    from cpdyn import ablation as ab
    from cpdyn.frames import parse_list, parse_tasks
    from cpdyn.models import BACKBONES, MODALITIES

    train = ab.TrainConfig(epochs=int(cfg["epochs"]), batch_size=int(cfg["batch_size"]), lr=float(cfg["lr"]), momentum=float(cfg["momentum"]),
                           precision=str(cfg["precision"]), seed=int(cfg["seed"]), optimiser=str(cfg["optimiser"]))
    folds = ab.parse_folds(cfg["folds"])
    specs = ab.ablation_grid(parse_list(cfg["backbones"], BACKBONES, "ablation.backbones"), parse_list(cfg["modalities"], MODALITIES, "ablation.modalities"),
                             parse_tasks(cfg["tasks"]), str(cfg["networks"]), folds, str(cfg["weights"]), str(cfg["head"]))
    fingerprint = ab.data_fingerprint(cfg["videos_csv"], cfg["segment_dir"])
    for spec in specs:
        keep = ab.is_selected(spec, cfg["select_backbone"], cfg["select_modality"], folds[0])
        ab.run_config(spec, cfg["videos_csv"], cfg["segment_dir"], train, float(cfg["val_frac"]), cfg["checkpoint_dir"], progress="console",
                      keep_model=keep, fingerprint=fingerprint, device=str(device))
        torch.distributed.barrier()


def train_lstms(cfg: dict, device: torch.device) -> None:
    from cpdyn import dynamics as dy

    lstm = dy.LSTMConfig(epochs=int(cfg["epochs"]), batch_size=int(cfg["batch_size"]), lr=float(cfg["lr"]), step_size=int(cfg["step_size"]),
                         gamma=float(cfg["gamma"]), window=int(cfg["window"]), ce_weight=float(cfg["ce_weight"]), scheme=str(cfg["scheme"]),
                         precision=str(cfg["precision"]), seed=int(cfg["seed"]))
    dy.train_stage(cfg["videos_csv"], cfg["segment_dir"], cfg["ablation_dir"], cfg["checkpoint_dir"], lstm, progress="console", device=str(device))
    torch.distributed.barrier()


STAGES = {"ablation": train_ablation, "lstm": train_lstms}


def launch(stage: str, params: dict, nproc: int, config_path: str | Path) -> None:
    """Run ``stage``'s training under ``torchrun --nproc_per_node nproc`` (from a notebook)."""
    import subprocess
    import sys

    from cpdyn.errors import CpdynError

    Path(config_path).parent.mkdir(parents=True, exist_ok=True)
    Path(config_path).write_text(json.dumps(params, default=str))
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", str(nproc), "-m", "cpdyn.train", stage, "--config", str(config_path)]
    run = subprocess.run(cmd, stdout=sys.__stderr__, stderr=sys.__stderr__)
    if run.returncode != 0:
        raise CpdynError(f"torchrun {stage} training failed (exit {run.returncode}); its output is above. Rerun with nproc 1 to train in this process.")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m cpdyn.train", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("stage", choices=tuple(STAGES))
    ap.add_argument("--config", required=True, help="JSON file with the stage notebook's parameters")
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
