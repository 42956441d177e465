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
import pickle
import warnings
import zipfile
from pathlib import Path

import numpy as np
import torch

from cpdyn.atomic import atomic_path
from cpdyn.config import PRECISIONS
from cpdyn.errors import CpdynError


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


def cpdyn_sources(module: str) -> list[Path]:
    """The source files of cpdyn module ``module`` and of every cpdyn module it imports, directly or
    through others (imports at any depth of the code count), read from the import statements."""
    import ast

    root = Path(__file__).resolve().parent

    def path_of(name: str) -> Path | None:
        parts = name.split(".")
        if parts[0] != "cpdyn" or len(parts) < 2:
            return None
        rel = Path(*parts[1:])
        for candidate in (root / rel.with_suffix(".py"), root / rel / "__init__.py"):
            if candidate.is_file():
                return candidate
        return None

    seen: dict[str, Path] = {}
    todo = [module]
    while todo:
        name = todo.pop()
        path = path_of(name)
        if name in seen or path is None:
            continue
        seen[name] = path
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                todo += [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                todo += [node.module] + [f"{node.module}.{a.name}" for a in node.names]
    return sorted(set(seen.values()))


def code_fingerprint(*sources) -> str:
    """sha256 of the source of ``sources`` (modules, or paths of source files such as the LSTM's C
    cell): checkpoints written by other code are not resumed."""
    import hashlib
    import inspect

    h = hashlib.sha256()
    for m in sources:
        h.update((Path(m).read_text() if isinstance(m, (str, os.PathLike)) else inspect.getsource(m)).encode())
    return h.hexdigest()[:16]


def plain_state(value):
    """``value`` as tensors and plain Python data only (what ``torch.load(weights_only=True)`` reads):
    numpy scalars become Python numbers, numpy arrays tensors, tuples lists; anything else is a bug."""
    if isinstance(value, np.generic):  # before float: numpy's float64 is a float subclass, and pickles as numpy
        return value.item()
    if isinstance(value, torch.Tensor) or value is None or isinstance(value, (bool, int, float, str)):
        return value
    if isinstance(value, np.ndarray):
        return torch.from_numpy(np.ascontiguousarray(value))
    if isinstance(value, dict):
        return {plain_state(k): plain_state(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain_state(v) for v in value]
    raise TypeError(f"a checkpoint holds tensors and plain data only, not {type(value).__name__}")


def save_checkpoint(path: str | os.PathLike, **state) -> None:
    """Write ``state`` (tensors and plain data: ``plain_state``) atomically; under torchrun only rank 0 writes."""
    if not is_main_process():
        return
    state = plain_state(state)
    with atomic_path(path, ".pt") as tmp:
        torch.save(state, tmp)


def load_checkpoint(path: str | os.PathLike) -> dict:
    """A checkpoint's tensors and plain data. ``weights_only=True``: a file that holds anything else
    (a pickled object, code) is refused before any of it runs."""
    path = Path(path)
    if not path.is_file():
        raise CpdynError(
            f"checkpoint {path} does not exist (or is not a regular file): run the stage that writes it (dvc repro)"
        )
    if not zipfile.is_zipfile(path):
        raise CpdynError(
            f"checkpoint {path} cannot be read (not a PyTorch checkpoint file); delete it, or write it again "
            "with dvc repro"
        )
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as err:
        raise CpdynError(
            f"checkpoint {path} holds more than tensors and plain data, so it was not loaded (nothing in it ran): "
            f"only load model files you trust, and write them again with this version of cpdyn (dvc repro). "
            f"({str(err).splitlines()[0]})"
        ) from None
    except Exception as err:
        raise CpdynError(
            f"checkpoint {path} cannot be read ({type(err).__name__}: {err}); delete it to start that training afresh"
        ) from None
    if not isinstance(state, dict):
        raise CpdynError(
            f"checkpoint {path} holds a {type(state).__name__}, not a cpdyn checkpoint (a dict): write it again with "
            "dvc repro"
        )
    return state


def resume(path: str | os.PathLike | None, params: dict) -> dict | None:
    """The checkpoint at ``path`` if it was written by a run with exactly these ``params``.

    A checkpoint that cannot be read safely (another version's, or not ours) is not resumed:
    a warning names it, and the training starts afresh and overwrites it."""
    if path is None or not Path(path).is_file():
        return None
    try:
        state = load_checkpoint(path)
    except CpdynError as err:
        warnings.warn(f"{err} Training afresh.", stacklevel=2)
        return None
    return state if state.get("params") == plain_state(params) else None
