"""Training plumbing shared by steps 3 and 4: precision, seeded batches, resumable checkpoints.

A checkpoint holds the model, the optimiser (and scheduler), the finished epoch, the history
so far and the run's params. ``resume`` only picks a checkpoint up when its params equal the
current run's, so changing ``params.yaml`` never continues a stale run. Batches come from a
permutation seeded by ``(seed, epoch)``, so a resumed run sees the same batches as an
uninterrupted one and gives identical numbers.
"""
from __future__ import annotations

import contextlib
import os
from pathlib import Path

import torch

from cpdyn.atomic import atomic_path
from cpdyn.errors import CpdynError

PRECISIONS = ("bf16", "fp32")


def autocast(precision: str, device: torch.device | str = "cpu"):
    """bf16 autocast (AMX on Sapphire Rapids CPUs, tensor cores on GPUs) or plain fp32."""
    if precision not in PRECISIONS:
        raise CpdynError(f"precision {precision!r}: use bf16 or fp32 (params.yaml)")
    if precision == "fp32":
        return contextlib.nullcontext()
    return torch.autocast(device_type=torch.device(device).type, dtype=torch.bfloat16)


def pick_device(name: str = "auto") -> torch.device:
    """``auto``: the GPU when there is one, else the CPU; or any torch device name."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def device_of(module: torch.nn.Module) -> torch.device:
    """Where ``module`` lives: functions move their inputs there, so only the caller picks the device."""
    return next(module.parameters()).device


def epoch_batches(n: int, batch_size: int, seed: int, epoch: int, shuffle: bool = True) -> list[torch.Tensor]:
    """Index batches for one epoch; the order depends only on (seed, epoch)."""
    if shuffle:
        order = torch.randperm(n, generator=torch.Generator().manual_seed(seed * 100_003 + epoch))
    else:
        order = torch.arange(n)
    return list(order.split(batch_size))


def save_checkpoint(path: str | os.PathLike, **state) -> None:
    with atomic_path(path, ".pt") as tmp:
        torch.save(state, tmp)


def load_checkpoint(path: str | os.PathLike) -> dict:
    try:
        return torch.load(path, map_location="cpu", weights_only=False)
    except Exception as err:
        raise CpdynError(f"checkpoint {path} cannot be read ({err}); delete it to start that training afresh") from err


def resume(path: str | os.PathLike | None, params: dict) -> dict | None:
    """The checkpoint at ``path`` if it was written by a run with exactly these ``params``."""
    if path is None or not Path(path).is_file():
        return None
    state = load_checkpoint(path)
    return state if state.get("params") == params else None
