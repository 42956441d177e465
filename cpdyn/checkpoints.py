"""Checkpoints: saved atomically, loaded safely (tensors and plain data only), resumed only by the run
that wrote them (same params, data and code), and ``TrainingRun``: what every training loop of steps 3
and 4 shares (resume after the last saved epoch, progress, a checkpoint every epoch), the loop itself
staying in the caller.
"""

from __future__ import annotations

import os
import pickle
import warnings
import zipfile
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from cpdyn.atomic import atomic_path
from cpdyn.errors import CpdynError
from cpdyn.progress import bar
from cpdyn.training import is_main_process


def cpdyn_sources(module: str, opaque: tuple[str, ...] = ()) -> list[Path]:
    """The source files of cpdyn module ``module`` and of every cpdyn module it imports, directly or
    through others (imports at any depth of the code count), read from the import statements; the imports
    of the files named in ``opaque`` are not followed. The module that builds step 4's registered networks
    (``registry.LOADER``) counts as importing each one's module (``registry.network_modules``): a
    class registered by its ``"module:Class"`` name is code the loader runs."""
    import ast
    import importlib
    import sys

    registry = importlib.import_module("cpdyn.dynamics.registry")  # by name: the registry is no code step 3 runs

    root = Path(__file__).resolve().parent

    def path_of(name: str) -> Path | None:
        parts = name.split(".")
        if parts[0] != "cpdyn" or len(parts) < 2:
            return None
        # the folders of its package: an imported package's own (a folder added to its __path__ counts), else cpdyn's
        package = sys.modules.get(".".join(parts[:-1]))
        folders = [Path(p) for p in getattr(package, "__path__", [])] or [root.joinpath(*parts[1:-1])]
        for folder in folders:
            for candidate in (folder / f"{parts[-1]}.py", folder / parts[-1] / "__init__.py"):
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
        if path.name in opaque:
            continue
        if name == registry.LOADER:
            todo += registry.network_modules()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                todo += [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                todo += [node.module] + [f"{node.module}.{a.name}" for a in node.names]
    return sorted(set(seen.values()))


# modules whose code cannot change a trained number: messages, the checks and defaults of params (their values
# are hashed with the run's params), atomic writing, progress bars, process pools
RESULT_NEUTRAL = ("config.py", "params_schema.py", "errors.py", "atomic.py", "progress.py", "workers.py")


def result_sources(module: str) -> list:
    """The code that can change what ``module`` trains: ``cpdyn_sources`` without the ``RESULT_NEUTRAL``
    modules, plus the one derivation of a param value in ``config`` (``head_widths``: the classifier's
    widths from ``ablation.head``). A checkpoint's code record is taken over these, so that adding a
    param of another stage (a field in config.py) retrains nothing. What those modules import counts only
    where the module's own code imports it too (``RESULT_NEUTRAL`` modules are opaque: what they import is not
    followed)."""
    from cpdyn import params_schema

    return [p for p in cpdyn_sources(module, opaque=RESULT_NEUTRAL) if p.name not in RESULT_NEUTRAL] + [
        params_schema.head_widths
    ]


def _source_text(source) -> tuple[str, str]:
    """(name, text) of a module, a function or a source file: a file of the package by its path from the
    package's parent folder (``cpdyn/frames.py``), code by its dotted name."""
    import inspect

    if isinstance(source, (str, os.PathLike)):
        path = Path(source).resolve()
        root = Path(__file__).resolve().parent.parent
        return (path.relative_to(root).as_posix() if path.is_relative_to(root) else str(path)), path.read_text()
    return f"{source.__module__}.{source.__qualname__}", inspect.getsource(source)


def code_fingerprint(*sources) -> str:
    """sha256 of the source of ``sources`` (modules, or paths of source files such as the LSTM's C
    cell): checkpoints written by other code are not resumed."""
    import hashlib

    h = hashlib.sha256()
    for m in sources:
        h.update(_source_text(m)[1].encode())
    return h.hexdigest()[:16]


def member_histories(rows: list[dict], n: int) -> list[pd.DataFrame]:
    """A stack's history rows (``{"epoch", ..., "members": [one row per member]}``, as a ``TrainingRun`` of a
    stack of ``n`` models keeps them) as one history (a DataFrame) per member."""
    shared = lambda row: {k: v for k, v in row.items() if k != "members"}  # noqa: E731
    return [pd.DataFrame([{**shared(row), **row["members"][m]} for row in rows]) for m in range(n)]


def code_files(*sources) -> dict[str, str]:
    """Per source (``code_fingerprint``'s) its name and the sha256 of its text: a checkpoint's record of the code
    that wrote it, so that a rerun names the files whose edit made it train afresh (``resume``)."""
    return {name: text_digest(text) for name, text in map(_source_text, sources)}


def text_digest(text: str) -> str:
    """A text's hash as ``code_files`` records a file's."""
    import hashlib

    return hashlib.sha256(text.encode()).hexdigest()[:12]


def digest_without(source: str, nodes) -> str:
    """``text_digest`` of a module's ``source`` without the lines of some of its top-level statements (``nodes``,
    from ``ast.parse(source).body``; a class or function from its first decorator): the part of a module that a
    code record keeps apart from its entries, so that an edit to one entry retrains that entry only."""
    cut = set()
    for node in nodes:
        first = min([node.lineno] + [d.lineno for d in getattr(node, "decorator_list", ())])
        cut.update(range(first - 1, node.end_lineno))
    return text_digest("".join(line for i, line in enumerate(source.splitlines(keepends=True)) if i not in cut))


def params_changes(saved, params, where: str = "") -> list[str]:
    """What differs between a checkpoint's ``saved`` params and a run's ``params`` (both plain data), one
    phrase a difference: a param's old and new value by its dotted name, a file of the ``code`` record
    (``code_files``) that changed, came or went."""
    if isinstance(saved, dict) and isinstance(params, dict):
        out = []
        for key in sorted(set(saved) | set(params), key=str):
            name = f"{where}.{key}" if where else str(key)
            if key not in saved:
                out.append(f"{name} is new")
            elif key not in params:
                out.append(f"{name} is gone")
            elif where == "" and key == "code" and isinstance(saved[key], dict) and isinstance(params[key], dict):
                old, new = saved[key], params[key]
                out += [f"{f} changed" for f in sorted(set(old) & set(new)) if old[f] != new[f]]
                out += [f"{f} is new code" for f in sorted(set(new) - set(old))]
                out += [f"{f} is no longer code of the run" for f in sorted(set(old) - set(new))]
            else:
                out += params_changes(saved[key], params[key], name)
        return out
    if saved == params:
        return []
    if where == "code":
        return ["the code changed (written by another version of cpdyn)"]

    def short(v) -> str:
        text = repr(v)
        return text if len(text) <= 40 else text[:37] + "..."

    return [f"{where or 'params'}: {short(saved)} -> {short(params)}"]


def notice(message: str) -> None:
    """A line for whoever runs the stage: on the process's real stderr (the console under ``dvc repro``, beside
    the progress bars; papermill keeps the notebook's own stderr), only from the main process."""
    import sys

    from tqdm import tqdm

    if is_main_process():
        tqdm.write(message, file=sys.__stderr__ or sys.stderr)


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


def load_checkpoint(path: str | os.PathLike, keys: tuple[str, ...] = (), stage: str = "") -> dict:
    """A checkpoint's tensors and plain data. ``weights_only=True``: a file that holds anything else
    (a pickled object, code) is refused before any of it runs. ``keys``: the entries it must hold (else a
    ``CpdynError`` naming the file and ``stage``, the DVC stage that writes it)."""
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
    rerun = f"dvc repro -f {stage}" if stage else "dvc repro"
    if not isinstance(state, dict):
        raise CpdynError(
            f"checkpoint {path} holds a {type(state).__name__}, not a cpdyn checkpoint (a dict): write it again with "
            f"{rerun}"
        )
    missing = [k for k in keys if k not in state]
    if missing:
        raise CpdynError(
            f"checkpoint {path} lacks {', '.join(map(repr, missing))}: it is not a file this stage wrote (or an older "
            f"cpdyn's); write it again with {rerun}"
        )
    return state


def load_weights(module, state: dict, path: str | os.PathLike, stage: str = "") -> None:
    """``module.load_state_dict(state["model"])``, a mismatch (other layers or shapes) a ``CpdynError``."""
    try:
        module.load_state_dict(state["model"])
    except (RuntimeError, TypeError, KeyError, AttributeError) as err:
        first = str(err).splitlines()[0] if str(err) else type(err).__name__
        raise CpdynError(
            f"checkpoint {path}: its weights do not fit the network it describes ({first}); write it again with "
            f"{f'dvc repro -f {stage}' if stage else 'dvc repro'}"
        ) from None


def resume(path: str | os.PathLike | None, params: dict) -> dict | None:
    """The checkpoint at ``path`` if it was written by a run with exactly these ``params``.

    A checkpoint that cannot be read safely (another version's, or not ours) is not resumed:
    a warning names it, and the training starts afresh and overwrites it. One written with other params,
    data or code is not resumed either, and ``notice`` says why: what changed (``params_changes``)."""
    if path is None or not Path(path).is_file():
        return None
    try:
        state = load_checkpoint(path)
    except CpdynError as err:
        warnings.warn(f"{err} Training afresh.", stacklevel=2)
        return None
    params = plain_state(params)
    if state.get("params") == params:
        return state
    changes = params_changes(state.get("params"), params)
    shown = "; ".join(changes[:4]) + (f"; and {len(changes) - 4} more" if len(changes) > 4 else "")
    notice(f"training afresh, not from {path}: {shown or 'its params differ'}")
    return None


class BestEpoch:
    """The epoch with the best validation score so far and a copy of the model's weights then; saved
    in the checkpoint like a module (``state_dict`` / ``load_state_dict``)."""

    def __init__(self):
        self.score, self.epoch, self.model = -1.0, 0, None

    def update(self, score: float, epoch: int, module: torch.nn.Module) -> None:
        if score > self.score:
            self.score, self.epoch = score, epoch
            self.model = {k: v.detach().cpu().clone() for k, v in module.state_dict().items()}

    def state_dict(self) -> dict:
        return {"score": self.score, "epoch": self.epoch, "model": self.model}

    def load_state_dict(self, state: dict) -> None:
        self.score, self.epoch, self.model = state["score"], state["epoch"], state["model"]


class TrainingRun:
    """Where one training run stands: the epochs left, the history so far, a checkpoint after every epoch.

    The training loop stays in the caller, as in torchvision's references::

        run = TrainingRun(checkpoint, run_params, {"model": net, "optimiser": opt}, epochs, progress, desc)
        for epoch in run.epochs():
            row = train_one_epoch(...)
            row.update(evaluate(...))
            run.end_epoch(epoch, row)

    A ``checkpoint`` written with the same ``run_params`` is resumed: the objects of ``saved`` (each with
    ``state_dict`` and ``load_state_dict``) are restored and the epochs start after its last one."""

    def __init__(
        self,
        checkpoint: str | os.PathLike | None,
        run_params: dict,
        saved: dict,
        epochs: int,
        progress=True,
        desc: str = "train",
        postfix: Callable[[dict], dict] | None = None,
    ):
        self.checkpoint, self.run_params, self.saved, self.postfix = checkpoint, run_params, saved, postfix
        self.history: list[dict] = []
        start = 1
        state = resume(checkpoint, run_params)
        if state is not None:
            for name, obj in saved.items():
                if name in state:
                    obj.load_state_dict(state[name])
            self.history, start = state["history"], state["epoch"] + 1
        progress = progress if is_main_process() else False
        self.bar = bar(range(start, epochs + 1), progress, desc=desc, unit="epoch", initial=start - 1, total=epochs)

    def epochs(self):
        """The epoch numbers left to train, with a progress bar."""
        return iter(self.bar)

    def end_epoch(self, epoch: int, row: dict) -> None:
        """Record ``row`` (the epoch's history row) and save the checkpoint of the run so far."""
        self.history.append(row)
        if self.postfix is not None:
            self.bar.set_postfix(self.postfix(row))
        if self.checkpoint is not None:
            save_checkpoint(
                self.checkpoint,
                **{name: obj.state_dict() for name, obj in self.saved.items()},
                epoch=epoch,
                history=self.history,
                params=self.run_params,
            )
