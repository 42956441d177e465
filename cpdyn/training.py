"""Training plumbing shared by steps 3 and 4: precision, seeded batches, resumable checkpoints.

A checkpoint holds the model, the optimiser (and scheduler), the finished epoch, the history
so far and the run's params. ``resume`` only picks a checkpoint up when its params equal the
current run's, so changing ``params.yaml`` never continues a stale run. Batches come from a
permutation seeded by ``(seed, epoch)``, so a resumed run sees the same batches as an
uninterrupted one and gives identical numbers.
"""

from __future__ import annotations

import contextlib

import torch

from cpdyn.errors import CpdynError
from cpdyn.params_schema import PRECISIONS, REMOVED_VALUES


def autocast(precision: str, device: torch.device | str = "cpu"):
    """Plain fp32 (the reference, on every machine) or bf16 autocast (an explicit choice: fast on AMX CPUs and
    GPUs, emulated and about 12x slower on an AVX2-only CPU); never chosen by probing the hardware."""
    if precision not in PRECISIONS:
        hint = REMOVED_VALUES.get(precision, "use fp32 or bf16 (params.yaml)")
        raise CpdynError(f"precision {precision!r}: {hint}")
    if precision == "fp32":
        return contextlib.nullcontext()
    return torch.autocast(device_type=torch.device(device).type, dtype=torch.bfloat16)


def pick_device(name: str = "auto") -> torch.device:
    """``auto``: the GPU when there is one, else the CPU; or any torch device name."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        device = torch.device(name)
    except RuntimeError:
        raise CpdynError(f"run.device {name!r} is not a torch device: use auto, cpu, cuda or cuda:N") from None
    if device.type == "cuda":
        count = torch.cuda.device_count() if torch.cuda.is_available() else 0
        if count == 0:
            raise CpdynError(
                f"run.device {name!r}: no CUDA GPU is visible here (torch.cuda.is_available() is False); set "
                "run.device: auto or cpu in params.yaml"
            )
        if (device.index or 0) >= count:
            raise CpdynError(f"run.device {name!r}: this machine has {count} CUDA GPU(s), cuda:0 to cuda:{count - 1}")
    elif device.type == "mps" and not torch.backends.mps.is_available():
        raise CpdynError(f"run.device {name!r}: MPS is not available here; set run.device: auto or cpu")
    return device


def device_of(module: torch.nn.Module) -> torch.device:
    """Where ``module`` lives: functions move their inputs there, so only the caller picks the device."""
    return next(module.parameters()).device


def dist_info() -> tuple[int, int]:
    """(rank, world size): (0, 1) unless running under torchrun with a process group."""
    if torch.distributed.is_available() and torch.distributed.is_initialized():
        return torch.distributed.get_rank(), torch.distributed.get_world_size()
    return 0, 1


def is_main_process() -> bool:
    return dist_info()[0] == 0


def epoch_batches(
    n: int, batch_size: int, seed: int, epoch: int, shuffle: bool = True, shard: bool | None = None
) -> list[torch.Tensor]:
    """This process's index batches for one epoch; the order depends only on (seed, epoch).

    A ``DistributedSampler`` shards the epoch's permutation: under torchrun with W processes each
    takes every W-th index and batches of ``batch_size // W``, so the W local batches of step k
    together are exactly the single-process run's global batch k. ``shard`` (default: when
    shuffling, i.e. training) off gives every process every index, for evaluation.
    """
    rank, world = dist_info() if (shuffle if shard is None else shard) else (0, 1)
    sampler = torch.utils.data.DistributedSampler(
        range(n), num_replicas=world, rank=rank, shuffle=shuffle, seed=seed, drop_last=False
    )
    sampler.set_epoch(epoch)
    local = torch.tensor(list(sampler), dtype=torch.long)
    return list(local.split(max(1, batch_size // world))) if len(local) else []


def distributed(module: torch.nn.Module) -> torch.nn.Module:
    """``module`` wrapped in DistributedDataParallel under torchrun (gradients averaged over
    processes), else itself."""
    if dist_info()[1] == 1:
        return module
    device = device_of(module)
    return torch.nn.parallel.DistributedDataParallel(
        module, device_ids=[device.index] if device.type == "cuda" else None
    )


def all_reduce_sum(values: list[float]) -> list[float]:
    """Sum per-process tallies (losses, counts) over processes; unchanged in a single process."""
    if dist_info()[1] == 1:
        return list(values)
    t = torch.tensor(values, dtype=torch.float64)
    torch.distributed.all_reduce(t)
    return t.tolist()
