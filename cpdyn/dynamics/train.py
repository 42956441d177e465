"""Step 4, LSTM dynamics: predict the next frame's feature map from a window of 3 frames.

The extractor and classifier of step 3 are frozen. For a window of frames ``t .. t+2`` the
LSTM predicts the feature map of frame ``t+3``; the loss is the paper's
``sum-MSE(predicted, features(frame t+3)) + 1000 * CE(classifier(predicted), label)``.

Two training schemes, same model and loss:

* ``cached`` (default): the frozen backbone runs once per frame; windows are cut from the
  cached feature maps and trained in batches.
* ``per_window`` (the original code): for every window the backbone runs on its 3 frames and
  on frame t+3 (4 passes), batch size 1, one optimiser step per window.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd
import torch

from cpdyn import stage_files as files
from cpdyn.checkpoints import (
    TrainingRun,
    code_files,
    digest_without,
    member_histories,
    result_sources,
    save_checkpoint,
    text_digest,
)
from cpdyn.dynamics.feature_cache import cache_features, extractor_videos, feature_maps, freeze, load_extractors
from cpdyn.dynamics.frozen_head import frozen_classifier
from cpdyn.dynamics.paper_lstm import FeatureLSTM, FeatureLSTMStack, auto_kernel, window_index, window_loss
from cpdyn.dynamics.registry import get_model, recipe_of, reference
from cpdyn.errors import CpdynError, ParamError
from cpdyn.frames import TASK_CLASSES, VideoSet, model_input
from cpdyn.models import GarmentNet
from cpdyn.progress import bar
from cpdyn.training import (
    all_reduce_sum,
    autocast,
    device_of,
    distributed,
    epoch_batches,
    is_main_process,
)

if TYPE_CHECKING:  # annotations only: step 5 imports this module and reads no lstm: key
    from cpdyn.config import LstmConfig


def check_window(window: int, sets: dict[str, VideoSet], param: str, needed: int = 1) -> None:
    """Every set holds at least one video with ``window + needed`` frames (a window and the frame it predicts),
    else a ``ParamError``: an LSTM with no window would train on nothing and report NaN."""
    for name, data in sets.items():
        longest = max((len(x) for x in data.inputs.values()), default=0)
        if longest < window + needed:
            raise ParamError(
                f"{param} {window} needs videos of at least {window + needed} frames, but the longest {name} video "
                f"has {longest}: lower {param} in params.yaml (and import.min_frames with it), or import longer videos"
            )


def _labels(data: VideoSet, task: str) -> dict[str, int]:
    return dict(zip(data.videos["video_id"], data.labels(task).tolist(), strict=True))


def _cached_batch(cache, index, window):
    inputs = torch.stack([cache[v][t : t + window] for v, t in index])
    targets = torch.stack([cache[v][t + window] for v, t in index])
    return inputs, targets


def _lstm_step(lstm, classify, inputs, targets, y, cfg, optimiser, kernel="auto") -> tuple[np.ndarray, int]:
    """One forward (and, with an optimiser, backward) pass over a batch of windows; returns the
    batch's summed (loss, sum-MSE, CE) and its correct predictions."""
    train = optimiser is not None
    device = inputs.device
    targets, y = targets.to(device), y.to(device)
    with torch.set_grad_enabled(train), autocast(cfg.precision, device):
        pred = lstm(inputs, kernel=kernel)
        logits = classify(pred)
    loss, sum_mse, ce = window_loss(pred, targets, logits, y, cfg.ce_weight)
    if train:
        optimiser.zero_grad(set_to_none=True)
        loss.backward()
        optimiser.step()
    return _window_tally(loss, sum_mse, ce, logits, y)


def _window_tally(loss, sum_mse, ce, logits, y) -> tuple[np.ndarray, int]:
    """A batch of windows' summed (loss, sum-MSE, CE) from its means, and its correct predictions."""
    return np.array([loss.item(), sum_mse.item(), ce.item()]) * len(y), int((logits.argmax(1) == y).sum())


def _history_columns(split: str, sums, correct, n_windows: int, elements: int) -> dict:
    """One split's history columns of the LSTM from an epoch's summed (loss, sum-MSE, CE) and correct windows:
    per window, and the MSE per feature element."""
    n = max(n_windows, 1)
    return {
        f"{split}_loss": sums[0] / n,
        f"{split}_sum_mse": sums[1] / n,
        f"{split}_mse_per_element": sums[1] / n / elements,
        f"{split}_ce": sums[2] / n,
        f"{split}_acc": correct / n,
    }


def _run_epoch_cached(lstm, classify, cache, labels, windows, *, cfg, epoch, optimiser, progress, desc):
    train = optimiser is not None
    lstm.train(train)
    sums, correct = np.zeros(3), 0
    batches = epoch_batches(len(windows), cfg.batch_size, cfg.seed, epoch, shuffle=train)
    for idx in bar(batches, desc=desc, unit="batch", leave=False, progress=progress):
        index = [windows[i] for i in idx.tolist()]
        inputs, targets = _cached_batch(cache, index, cfg.window)
        batch_sums, ok = _lstm_step(
            lstm, classify, inputs, targets, torch.tensor([labels[v] for v, _ in index]), cfg, optimiser
        )
        sums += batch_sums
        correct += ok
    return sums, correct


def _run_epoch_per_window(lstm, net, task, data, labels, windows, *, cfg, epoch, optimiser, progress, desc):
    """The original scheme: 4 backbone passes per window (one frame each), batch 1, one step per
    window, torch's own LSTM and the unfolded pooling and head."""
    train = optimiser is not None
    lstm.train(train)
    sums, correct = np.zeros(3), 0
    order = epoch_batches(len(windows), 1, cfg.seed, epoch, shuffle=train)
    for idx in bar(order, desc=desc, unit="window", leave=False, progress=progress):
        v, t = windows[int(idx)]
        frames = data.inputs[v]
        device = device_of(net)
        with torch.no_grad(), autocast(cfg.precision, device):  # as the original: one frame per pass, window + 1 passes
            maps = [
                net.features(
                    model_input(frames[i : i + 1], device).contiguous(memory_format=torch.channels_last)
                ).float()
                for i in range(t, t + cfg.window + 1)
            ]
        feats, target = torch.cat(maps[:-1]), maps[-1]
        batch_sums, ok = _lstm_step(
            lstm,
            lambda pred: net.classify(pred, task),
            feats[None],
            target,
            torch.tensor([labels[v]]),
            cfg,
            optimiser,
            kernel="torch",
        )
        sums += batch_sums
        correct += ok
    return sums, correct


def _split_windows(videos: VideoSet, window: int) -> list[tuple[str, int]]:
    """Every training window of a split's videos (``window_index`` of their lengths)."""
    return window_index({v: len(videos.inputs[v]) for v in videos.videos["video_id"]}, window)


def train_lstm(
    net: GarmentNet,
    task: str,
    train: VideoSet,
    val: VideoSet,
    cfg: LstmConfig,
    checkpoint: str | os.PathLike | None = None,
    run_params: dict | None = None,
    progress: bool = True,
    stop_after_epoch: int | None = None,
    train_cache: dict | None = None,
    val_cache: dict | None = None,
) -> tuple[FeatureLSTM, pd.DataFrame]:
    """Train a ``FeatureLSTM`` for ``task`` on top of the frozen ``net``; returns it and its history.

    History columns per epoch: loss, sum-MSE per window, MSE per feature element, CE and accuracy
    of the predicted feature map's class, for train and val. Checkpoints/resume as in step 3.
    """
    check_window(cfg.window, {"training": train, "validation": val}, "lstm.window")
    freeze(net, fold_head=cfg.scheme == "cached")  # per_window is the original code, unfolded head included
    if cfg.scheme == "cached":
        train_cache = train_cache if train_cache is not None else cache_features(net, train, cfg.precision, progress)
        val_cache = val_cache if val_cache is not None else cache_features(net, val, cfg.precision, progress)
        c, h, w = next(iter(train_cache.values())).shape[1:]
        classify = frozen_classifier(net, task, (c, h, w))
    else:
        c, h, w = feature_maps(net, next(iter(train.inputs.values()))[:1], cfg.precision).shape[1:]
        classify = None
    elements = c * h * w
    torch.manual_seed(cfg.seed)
    lstm = FeatureLSTM(h * w).to(device_of(net))
    optimiser = torch.optim.Adam(lstm.parameters(), lr=cfg.lr)
    scheduler = torch.optim.lr_scheduler.StepLR(optimiser, step_size=cfg.step_size, gamma=cfg.gamma)
    run_params = {"lstm": recipe_of(cfg, reference().name), "task": task, **(run_params or {})}
    train_labels, val_labels = _labels(train, task), _labels(val, task)
    train_windows, val_windows = _split_windows(train, cfg.window), _split_windows(val, cfg.window)
    model = distributed(lstm)
    progress = progress if is_main_process() else False

    run = TrainingRun(
        checkpoint,
        run_params,
        {"model": lstm, "optimiser": optimiser, "scheduler": scheduler},
        cfg.epochs,
        progress,
        desc=f"LSTM {task}",
        postfix=lambda row: {"val_acc": round(row["val_acc"], 3), "mse": round(row["val_mse_per_element"], 5)},
    )
    epoch_data = {
        "train": (train, train_windows, train_labels, train_cache),
        "val": (val, val_windows, val_labels, val_cache),
    }
    for epoch in run.epochs():
        row = {"epoch": epoch, "lr": optimiser.param_groups[0]["lr"]}
        shared = {"net": net, "task": task, "classify": classify, "elements": elements, "cfg": cfg, "epoch": epoch}
        row.update(lstm_epoch(model, epoch_data["train"], optimiser=optimiser, progress=progress, **shared))
        row.update(lstm_epoch(lstm, epoch_data["val"], optimiser=None, progress=progress, **shared))
        scheduler.step()
        run.end_epoch(epoch, row)
        if stop_after_epoch is not None and epoch >= stop_after_epoch:
            break
    return lstm, pd.DataFrame(run.history)


def train_lstm_stack(
    net: GarmentNet,
    tasks: tuple[str, ...],
    train: VideoSet,
    val: VideoSet,
    cfg: LstmConfig,
    train_cache: dict,
    val_cache: dict,
    checkpoint: str | os.PathLike | None = None,
    run_params: dict | None = None,
    progress: bool = True,
    stop_after_epoch: int | None = None,
) -> dict[tuple[str, int], tuple[FeatureLSTM, pd.DataFrame]]:
    """``train_lstm`` of every task of ``tasks`` (read off one frozen ``net`` and its cached feature maps) and every
    training seed of ``cfg.seed_list()``, as one ``FeatureLSTMStack`` through the fused cell on the CPU: (task,
    seed) -> (its LSTM, its history), each what ``train_lstm`` gives it alone (the same initial weights, the seed's
    batches, its own loss and Adam state): bit for bit where a batch is one of ``FeatureLSTM``'s chunks (the
    default sizes; ``tests/test_lstm_stack.py``), else within float rounding (alone, a batch of larger feature maps
    runs in chunks, and its gradient sums in another order). One checkpoint holds the stack; a rerun resumes it."""
    check_window(cfg.window, {"training": train, "validation": val}, "lstm.window")
    freeze(net)
    seeds = cfg.seed_list()
    members = [(task, seed) for task in tasks for seed in seeds]
    reads = tuple(seeds.index(seed) for _, seed in members)  # the tasks share each seed's batches
    c, h, w = next(iter(train_cache.values())).shape[1:]
    classify = {task: frozen_classifier(net, task, (c, h, w)) for task in tasks}
    lstms = []
    for _, seed in members:
        torch.manual_seed(seed)
        lstms.append(FeatureLSTM(h * w).to(device_of(net)))
    stack = FeatureLSTMStack(lstms)
    optimiser = torch.optim.Adam(stack.parameters(), lr=cfg.lr)
    scheduler = torch.optim.lr_scheduler.StepLR(optimiser, step_size=cfg.step_size, gamma=cfg.gamma)
    recipe = {k: v for k, v in recipe_of(cfg, reference().name).items() if k != "seed"}
    run = TrainingRun(
        checkpoint,
        {"lstm": recipe, "seeds": list(seeds), "tasks": list(tasks), **(run_params or {})},
        {"model": stack, "optimiser": optimiser, "scheduler": scheduler},
        cfg.epochs,
        progress if is_main_process() else False,
        desc=f"LSTM {', '.join(tasks)} ({len(seeds)} seeds)",
        postfix=lambda row: {"val_acc": round(float(np.mean([m["val_acc"] for m in row["members"]])), 3)},
    )
    labels = {split: {task: _labels(d, task) for task in tasks} for split, d in (("train", train), ("val", val))}
    windows = {"train": _split_windows(train, cfg.window), "val": _split_windows(val, cfg.window)}
    caches = {"train": train_cache, "val": val_cache}
    trainer = distributed(stack)
    for epoch in run.epochs():
        rows = [{} for _ in members]
        for split in ("train", "val"):
            step = {"optimiser": optimiser if split == "train" else None, "cfg": cfg, "epoch": epoch}
            module = trainer if split == "train" else stack
            columns = _stack_epoch(
                module,
                members,
                seeds,
                reads,
                classify,
                caches[split],
                labels[split],
                windows[split],
                **step,
                split=split,
                elements=c * h * w,
            )
            for row, member_columns in zip(rows, columns, strict=True):
                row.update(member_columns)
        lr = optimiser.param_groups[0]["lr"]
        scheduler.step()
        run.end_epoch(epoch, {"epoch": epoch, "lr": lr, "members": rows})
        if stop_after_epoch is not None and epoch >= stop_after_epoch:
            break
    histories = member_histories(run.history, len(members))
    return {member: (stack.member(m).to(device_of(net)).eval(), histories[m]) for m, member in enumerate(members)}


def _stack_epoch(
    module, members, seeds, reads, classify, cache, labels, windows, *, optimiser, cfg, epoch, split, elements
):
    """One epoch of a ``FeatureLSTMStack`` over one split's windows, member m in the order of seed
    ``seeds[reads[m]]`` (one batch a seed, cut once for every member that reads it): per member its history
    columns, as ``lstm_epoch`` writes them."""
    train = optimiser is not None
    module.train(train)
    orders = [epoch_batches(len(windows), cfg.batch_size, s, epoch, shuffle=train) for s in seeds]
    sums, correct = np.zeros((len(members), 3)), np.zeros(len(members))
    for k in range(len(orders[0])):
        batches = [[windows[i] for i in order[k].tolist()] for order in orders]
        cut = [_cached_batch(cache, index, cfg.window) for index in batches]
        inputs = torch.stack([x for x, _ in cut])
        device = inputs.device
        with torch.set_grad_enabled(train), autocast(cfg.precision, device):
            pred = module(inputs, reads)
        losses = []
        for m, (task, _) in enumerate(members):
            y = torch.tensor([labels[task][v] for v, _ in batches[reads[m]]], device=device)
            with torch.set_grad_enabled(train), autocast(cfg.precision, device):
                logits = classify[task](pred[m])
            loss, sum_mse, ce = window_loss(pred[m], cut[reads[m]][1].to(device), logits, y, cfg.ce_weight)
            losses.append(loss)
            batch_sums, ok = _window_tally(loss, sum_mse, ce, logits, y)
            sums[m] += batch_sums
            correct[m] += ok
        if train:
            optimiser.zero_grad(set_to_none=True)
            torch.stack(losses).sum().backward()
            optimiser.step()
    if train:  # under torchrun: every process's share of the batches
        sums = np.array(all_reduce_sum(sums.ravel().tolist())).reshape(sums.shape)
        correct = np.array(all_reduce_sum(correct.tolist()))
    return [_history_columns(split, s, ok, len(windows), elements) for s, ok in zip(sums, correct, strict=True)]


def lstm_epoch(
    module, data: tuple, *, net, task: str, classify, elements: int, cfg: LstmConfig, epoch: int, optimiser, progress
) -> dict:
    """One epoch of the LSTM over one split's windows: training with an ``optimiser`` (its per-process sums
    added over processes), evaluation without (``module`` then the bare LSTM: every process sees every
    window). ``data``: (videos, windows, labels, feature cache). Returns the split's history columns."""
    videos, windows, labels, cache = data
    split = "train" if optimiser is not None else "val"
    run = {"cfg": cfg, "epoch": epoch, "optimiser": optimiser, "progress": progress}
    if cfg.scheme == "cached":
        sums, correct = _run_epoch_cached(module, classify, cache, labels, windows, **run, desc=f"{split} {epoch}")
    else:
        sums, correct = _run_epoch_per_window(
            module, net, task, videos, labels, windows, **run, desc=f"{split} {epoch}"
        )
    if optimiser is not None:
        *sums, correct = all_reduce_sum([*sums, correct])
        sums = np.array(sums)
    return _history_columns(split, sums, correct, len(windows), elements)


@torch.no_grad()
def window_probabilities(
    lstm: FeatureLSTM,
    net: GarmentNet,
    task: str,
    maps: torch.Tensor,
    window: int,
    precision: str,
    classify: torch.nn.Module | None = None,
) -> np.ndarray:
    """Softmax class probabilities of every window of one video's feature maps ``[T, C, h, w]``,
    the window sliding by one frame: ``[T - window + 1, n_classes]``; window i (0-based) covers
    frames i .. i+window-1 and is available as soon as frame i+window-1 has been seen. (Training
    windows stop one earlier, since they need frame t+window as the target; a robot deciding
    online needs no target, so every window counts, and the streaming predictor gives the same.)"""
    lstm.eval()
    n = len(maps) - window + 1
    if n < 1:
        return np.zeros((0, len(TASK_CLASSES[task])))
    windows = torch.stack([maps[t : t + window] for t in range(n)]).to(device_of(net))
    classify = classify if classify is not None else frozen_classifier(net, task, tuple(maps.shape[1:]))
    with autocast(precision, device_of(net)):
        logits = classify(lstm(windows))
    return torch.softmax(logits.float(), 1).cpu().numpy()


def save_lstm(
    path, lstm: FeatureLSTM, task: str, cfg: LstmConfig, metrics: dict, history: pd.DataFrame, extractor: str
) -> None:
    save_checkpoint(
        path,
        model={k: v.cpu() for k, v in lstm.state_dict().items()},
        map_hw=lstm.map_hw,
        task=task,
        lstm=asdict(cfg),
        metrics=metrics,
        history=history.to_dict("records"),
        extractor=extractor,
    )


def load_lstm(path) -> tuple[FeatureLSTM, dict]:
    from cpdyn.checkpoints import load_checkpoint, load_weights
    from cpdyn.errors import CpdynError

    state = load_checkpoint(path, keys=("map_hw", "model"), stage="lstm")
    hw = state["map_hw"]
    if not (isinstance(hw, int) and not isinstance(hw, bool) and 0 < hw <= 1 << 20):
        raise CpdynError(
            f"checkpoint {path}: map_hw {hw!r} is not a feature-map size; write it again: dvc repro -f lstm"
        )
    lstm = FeatureLSTM(hw)
    load_weights(lstm, state, path, "lstm")
    lstm.eval()
    return lstm, state


def videos_window_probabilities(
    lstm: FeatureLSTM,
    net: GarmentNet,
    task: str,
    data: VideoSet,
    window: int,
    precision: str,
    cache: dict[str, torch.Tensor] | None = None,
) -> dict[str, np.ndarray]:
    """``window_probabilities`` of every video of ``data`` (feature maps computed once per frame)."""
    cache = cache if cache is not None else cache_features(net, data, precision, progress=False)
    classify = frozen_classifier(net, task, tuple(next(iter(cache.values())).shape[1:])) if cache else None
    return {
        v: window_probabilities(lstm, net, task, cache[v], window, precision, classify) for v in data.videos["video_id"]
    }


@dataclasses.dataclass
class TrainedModel:
    """One model of ``lstm.models`` other than the reference, trained for one task and seed."""

    model: torch.nn.Module
    history: pd.DataFrame  # one row per epoch
    epoch: int  # the epoch whose weights were kept


@dataclasses.dataclass
class SeedModels:
    """What one training seed trained for one task: the paper's LSTM with its history, and every other model of
    ``lstm.models`` by its registry name."""

    lstm: FeatureLSTM
    history: pd.DataFrame
    models: dict[str, TrainedModel]


@dataclasses.dataclass
class TaskModels(SeedModels):
    """Step 4's result for one task on one fold: the first seed's models (``SeedModels``), the frozen extractor
    (``net`` and its saved ``state``), the videos and their cached feature maps (split -> video -> maps), and
    every further seed's models."""

    net: GarmentNet
    state: dict
    data: VideoSet
    cache: dict[str, dict[str, torch.Tensor]]
    seeds: dict[int, SeedModels]


def train_stage(
    videos_csv,
    segment_dir,
    ablation_dir,
    checkpoint_dir,
    cfg: LstmConfig,
    progress=True,
    *,
    device: str,
    feature_caches: dict[str, dict[str, dict[str, torch.Tensor]]] | None = None,
) -> dict[str, TaskModels]:
    """Step 4 for every task step 3 selected, on one fold: per training seed (``cfg.seed_list()``) one LSTM per
    task on its frozen extractor and the other models of ``lstm.models``.

    Returns task -> ``TaskModels``: the first seed's models, with ``seeds``: every further seed's
    (``SeedModels``). Feature maps are cached once per extractor (a joint network serves both tasks and every
    seed). With the cached scheme the paper's LSTMs of every task and seed train as one stack on the CPU
    (``train_lstm_stack``), the seeds of each model with a stacked form (``stacked_forward``: the GRU and the frame
    readout) as one stack per task (``stacked``), the motion-input model one seed after another; with
    ``per_window`` (the original code) everything one by one.
    Checkpoints in ``checkpoint_dir`` make a rerun resume (and let a torchrun launch or a worker process hand its
    finished models to the notebook). ``feature_caches``: per task the fold's feature maps (split -> video ->
    maps) that a worker process computed for the same extractor on the same ``THREADS`` (the same floats), used
    instead of computing them again; None: computed here."""

    from cpdyn.dynamics import lstm_kernel
    from cpdyn.models import code_record
    from cpdyn.training import pick_device

    extractors = load_extractors(ablation_dir)
    split_csv = Path(ablation_dir) / files.SPLIT
    code = step_4_code(lstm_kernel.CELL_SOURCE)
    loaded, data, caches, params = {}, {}, {}, {}  # per extractor its videos and maps; per task what it reads
    seeds = cfg.seed_list()
    for task, (net, state) in extractors.items():
        freeze(net.to(pick_device(device)))
        if id(net) not in loaded:
            videos = extractor_videos(net, videos_csv, segment_dir, split_csv)
            shown = progress if is_main_process() else False
            loaded[id(net)] = (
                videos,
                feature_caches[task]
                if feature_caches is not None
                else {s: cache_features(net, videos.subset(s), cfg.precision, shown) for s in ("train", "val", "test")},
            )
        data[task], caches[task] = loaded[id(net)]
        extractor_code = code_record(state["spec"]["backbone"])  # what the extractor's network runs of models.py
        params[task] = {
            "extractor": state["spec"],
            "extractor_history": state["history"][-1],
            "split": data[task].videos[["video_id", "split"]].values.tolist(),
            "code": {**code["lstm"], **extractor_code},
            "model_code": {kind: {**own, **extractor_code} for kind, own in code.items() if kind != "lstm"},
        }
    nets = {task: net for task, (net, _) in extractors.items()}
    if cfg.scheme == "cached":
        by_seed = _train_stacks(nets, data, caches, params, cfg, checkpoint_dir, progress)
    else:
        by_seed = _train_one_by_one(nets, data, caches, params, cfg, checkpoint_dir, progress)
    out = {}
    for task, (net, state) in extractors.items():
        runs = dict(by_seed[task])
        first = runs.pop(seeds[0])
        out[task] = TaskModels(first.lstm, first.history, first.models, net, state, data[task], caches[task], runs)
    return out


# the step-4 code only the paper's LSTM runs, and only the other models (with the modules of their networks,
# ``registry.network_modules``, recorded per model by ``network_code``): an edit to one side retrains that side only
LSTM_ONLY = ("cpdyn/dynamics/paper_lstm.py", "cpdyn/dynamics/lstm_kernel.py", "cpdyn/dynamics/lstm_cell.c")
MOTION_ONLY = ("cpdyn/dynamics/motion.py", "cpdyn/dynamics/stacked.py", "cpdyn/dynamics/stacked_ops.py")


def step_4_code(*extra) -> dict[str, dict[str, str]]:
    """The code records (``checkpoints.code_files``) of step 4's models: ``lstm`` (the paper's LSTM) and one per
    registered model beside it (its registry name: ``sequence``, ``motion``, ...). Each holds this module's
    ``result_sources`` and ``extra`` (the LSTM's C cell) without the other side's own modules (``LSTM_ONLY``,
    ``MOTION_ONLY`` and the networks' modules) and without ``models.py``, which a run records as its extractor's
    backbone runs it (``models.code_record``); a model beside the LSTM also holds what of the networks' modules it
    runs (``network_code``). So an edit to one model's class retrains that model only."""
    from cpdyn.dynamics.registry import DYNAMICS_MODELS, network_modules

    record = code_files(*result_sources(__name__), *extra)
    networks = {_module_file(m) for m in network_modules()}
    motion_only = set(MOTION_ONLY) | networks
    shared_registry, entries = registry_code()
    record = {k: v for k, v in record.items() if k != "cpdyn/models.py"} | {REGISTRY_FILE: shared_registry}
    beside = {k: v for k, v in record.items() if k not in LSTM_ONLY and k not in networks}
    lstm = {k: v for k, v in record.items() if k not in motion_only}
    out = {"lstm": lstm | {f"{REGISTRY_FILE}:{reference().name}": entries[reference().name]}}
    for name, entry in DYNAMICS_MODELS.items():
        if not entry.reference:
            out[name] = {**beside, **network_code(name), f"{REGISTRY_FILE}:{name}": entries[name]}
    return out


REGISTRY_FILE = "cpdyn/dynamics/registry.py"


def registry_code() -> tuple[str, dict[str, str]]:
    """The registry module as ``code_files`` would hash it, in parts: its text without the ``register(...)``
    statements (the code every model runs), and each entry's statement by its name. So an edit to one entry (its
    title, its params, its network) retrains that model only."""
    import ast

    from cpdyn.dynamics import registry

    source = Path(registry.__file__).read_text()
    entries, cut = {}, []
    for node in ast.parse(source).body:
        call = node.value if isinstance(node, ast.Expr) else None
        if isinstance(call, ast.Call) and isinstance(call.func, ast.Name) and call.func.id == "register":
            model = call.args[0]
            name = model.args[0].value if isinstance(model, ast.Call) and model.args else None
            if not isinstance(name, str):
                raise CpdynError(f"{REGISTRY_FILE}:{node.lineno}: register(DynamicsModel(...)) with its name first")
            entries[name] = text_digest(ast.get_source_segment(source, node))
            cut.append(node)
    return digest_without(source, cut), entries


def _module_file(module: str) -> str:
    return "cpdyn/" + module.removeprefix("cpdyn.").replace(".", "/") + ".py"


def network_code(kind: str) -> dict[str, str]:
    """What of the registered networks' modules (``registry.network_modules``) model ``kind`` runs, file by file
    as ``code_files`` records it: each module without the classes of the registered networks (its shared code:
    the trainer, the normalisation, the loader) as ``path``, and ``kind``'s class with its cpdyn base classes as
    ``path:Class``. So an edit to one model's class retrains that model (and those derived from it) only, one
    to the shared code every model beside the LSTM."""
    import ast
    import importlib
    import inspect

    from cpdyn.dynamics.registry import DYNAMICS_MODELS, get_model, network_modules

    classes = {entry.network.partition(":")[2] for entry in DYNAMICS_MODELS.values() if isinstance(entry.network, str)}
    out = {}
    for module in network_modules():
        path = Path(importlib.import_module(module).__file__)
        source = path.read_text()
        cut = [node for node in ast.parse(source).body if isinstance(node, ast.ClassDef) and node.name in classes]
        out[_module_file(module)] = digest_without(source, cut)
    for cls in get_model(kind).network_class().__mro__:
        if cls.__module__.startswith("cpdyn."):
            out[f"{_module_file(cls.__module__)}:{cls.__qualname__}"] = text_digest(inspect.getsource(cls))
    return out


def side_params(params: dict, side: str) -> dict:
    """A task's run params for one side of step 4 (``step_4_code``): the paper's LSTM (``lstm``) keeps ``code``;
    a model beside it (``side``: its registry name) has its own record (``model_code[side]``) as ``code``."""
    out = {k: v for k, v in params.items() if k != "model_code"}
    if side != "lstm" and "model_code" in params:
        out["code"] = params["model_code"][side]
    return out


def trainer_arguments(entry_name: str, recipe: dict, trainer, given: tuple[str, ...] = ()) -> dict:
    """A registry entry's recipe (``recipe_of``: its ``params``' values) as ``trainer``'s keyword arguments, by
    name: ``sequence_lr`` -> ``lr``; those in ``given`` are passed by the caller. A param that is no argument of
    the trainer is a ``ParamError`` that names it, the entry and the trainer's arguments (its value would
    otherwise be hashed and never used, or fail as a ``TypeError`` deep in training)."""
    import inspect

    accepted = {
        name
        for name, p in inspect.signature(trainer).parameters.items()
        if p.kind is inspect.Parameter.KEYWORD_ONLY and name not in ("checkpoint", "run_params", "progress")
    }
    args = {k.removeprefix("sequence_"): v for k, v in recipe.items() if k.removeprefix("sequence_") not in given}
    unknown = sorted(set(args) - accepted)
    if unknown:
        raise ParamError(
            f"dynamics model {entry_name!r}: its param(s) {', '.join(unknown)} (its entry's params in "
            f"cpdyn/dynamics/registry.py) are no argument of {trainer.__module__}.{trainer.__qualname__}, which "
            f"takes {', '.join(sorted(accepted))}: give the trainer that argument, or leave the param out of the entry"
        )
    return args


def check_trainers(cfg: LstmConfig) -> None:
    """Every model of ``lstm.models`` beside the paper's LSTM gives its trainers only arguments they take
    (``trainer_arguments``), checked before any training."""
    from cpdyn.dynamics.motion import train_motion_model
    from cpdyn.dynamics.stacked import train_motion_stack

    for entry in map(get_model, cfg.model_list()):
        if not entry.reference:
            recipe = recipe_of(cfg, entry.name)
            trainer_arguments(entry.name, recipe, train_motion_model)
            if hasattr(entry.network_class(), "stacked_forward"):
                trainer_arguments(entry.name, recipe, train_motion_stack, given=("seed",))


def motion_stack_file(checkpoint_dir, kind: str, task: str):
    """The checkpoint of the stack of ``kind``'s models for ``task`` (a member per seed), in a fold's folder."""
    from pathlib import Path

    return Path(checkpoint_dir) / f"{kind}_{task}_stack.pt"


def _train_stacks(nets, data, caches, params, cfg: LstmConfig, checkpoint_dir, progress) -> dict:
    """Every model of every task and seed: the paper's LSTMs of the tasks that read one extractor as one stack of
    every task and seed (``_train_lstms``), the seeds of each other model kind with a stacked form as one stack per
    task (``stacked``), the rest one seed after another: task -> seed -> ``SeedModels``."""
    from cpdyn.dynamics.stacked import train_motion_stack

    seeds = cfg.seed_list()
    shown = progress if is_main_process() else False
    lstms = _train_lstms(nets, data, caches, params, cfg, checkpoint_dir, progress)
    out = {}
    for task in nets:
        trained = {seed: {} for seed in seeds}
        entries = [m for m in map(get_model, cfg.model_list()) if not m.reference]
        inputs = motion_inputs(data[task], caches[task], task) if entries else {}
        for entry in entries:
            recipe = recipe_of(cfg, entry.name)
            if not hasattr(entry.network_class(), "stacked_forward"):  # no stacked form: one seed after another
                for seed in seeds:
                    ckpt_dir = files.seed_dir(checkpoint_dir, seed, seeds[0]) if checkpoint_dir is not None else None
                    one = dataclasses.replace(cfg, seed=seed, models=f"{reference().name},{entry.name}")
                    trained[seed] |= train_motion_models(
                        task, data[task], caches[task], one, ckpt_dir, params[task], progress
                    )
                continue
            stacked = train_motion_stack(
                entry.name,
                task,
                inputs["train"],
                inputs["val"],
                seeds=seeds,
                **trainer_arguments(entry.name, recipe, train_motion_stack, given=("seed",)),
                checkpoint=motion_stack_file(checkpoint_dir, entry.name, task) if checkpoint_dir is not None else None,
                run_params={**side_params(params[task], entry.name), "recipe": recipe, "precision": cfg.precision},
                progress=shown,
            )
            for seed, (model, history, epoch) in zip(seeds, stacked, strict=True):
                trained[seed][entry.name] = TrainedModel(model, history, epoch)
        out[task] = {seed: SeedModels(*lstms[task][seed], trained[seed]) for seed in seeds}
    return out


def lstm_stack_file(checkpoint_dir, tasks: tuple[str, ...]) -> Path:
    """The checkpoint of the stack of the paper's LSTMs of ``tasks`` (a member per task and seed), in a fold's
    folder."""
    return Path(checkpoint_dir) / f"lstm_{'+'.join(tasks)}_stack.pt"


def _stack_params(task_params: dict[str, dict]) -> dict:
    """The run params of a stack of the tasks' LSTMs from each task's (``side_params``): the tasks read one
    extractor, so their code record is one, kept at the top as ``code`` (a rerun names the files that changed,
    ``checkpoints.resume``), and the rest per task."""
    out = {"task_params": {t: {k: v for k, v in p.items() if k != "code"} for t, p in task_params.items()}}
    codes = [p["code"] for p in task_params.values() if "code" in p]
    return {**({"code": codes[0]} if codes else {}), **out}


def _train_lstms(nets, data, caches, params, cfg: LstmConfig, checkpoint_dir, progress) -> dict:
    """The paper's LSTM of every task and seed: task -> seed -> (LSTM, history). On the CPU with the fused cell the
    tasks that read one extractor train as one stack (``train_lstm_stack``: every seed of each, each member what it
    trains to alone), else (a GPU: cuDNN's LSTM; no C compiler: torch's eager kernels) one seed after another
    (``train_lstm``)."""
    from cpdyn.dynamics.lstm_kernel import fused_cell

    seeds = cfg.seed_list()
    out = {task: {} for task in nets}
    by_extractor = {}
    for task, net in nets.items():
        by_extractor.setdefault(id(net), []).append(task)
    for tasks in map(tuple, by_extractor.values()):
        net = nets[tasks[0]]
        if auto_kernel(device_of(net)) != "fused" or fused_cell() is None:
            for task in tasks:
                for seed in seeds:
                    out[task][seed] = _train_seed_lstm(
                        net, task, data, caches, params, cfg, seed, checkpoint_dir, progress
                    )
            continue
        stacked = train_lstm_stack(
            net,
            tasks,
            data[tasks[0]].subset("train"),
            data[tasks[0]].subset("val"),
            cfg,
            caches[tasks[0]]["train"],
            caches[tasks[0]]["val"],
            lstm_stack_file(checkpoint_dir, tasks) if checkpoint_dir is not None else None,
            _stack_params({task: side_params(params[task], "lstm") for task in tasks}),
            progress,
        )
        for (task, seed), trained in stacked.items():
            out[task][seed] = trained
    return out


def _train_seed_lstm(net, task, data, caches, params, cfg: LstmConfig, seed: int, checkpoint_dir, progress):
    """The paper's LSTM of ``task`` with training seed ``seed``, on the task's cached feature maps, its checkpoint
    in the seed's folder: (LSTM, history)."""
    seeds = cfg.seed_list()
    ckpt_dir = files.seed_dir(checkpoint_dir, seed, seeds[0]) if checkpoint_dir is not None else None
    return train_lstm(
        net,
        task,
        data[task].subset("train"),
        data[task].subset("val"),
        dataclasses.replace(cfg, seed=seed),
        files.lstm_model(ckpt_dir, task) if ckpt_dir is not None else None,
        side_params(params[task], "lstm"),
        progress,
        train_cache=caches[task]["train"],
        val_cache=caches[task]["val"],
    )


def _train_one_by_one(nets, data, caches, params, cfg: LstmConfig, checkpoint_dir, progress) -> dict:
    """Every model of every task and seed, one after another (the ``per_window`` scheme): task -> seed ->
    ``SeedModels``."""
    seeds = cfg.seed_list()
    out = {}
    for task, net in nets.items():
        out[task] = {}
        for seed in seeds:
            ckpt_dir = files.seed_dir(checkpoint_dir, seed, seeds[0]) if checkpoint_dir is not None else None
            lstm, history = _train_seed_lstm(net, task, data, caches, params, cfg, seed, checkpoint_dir, progress)
            seed_cfg = dataclasses.replace(cfg, seed=seed)
            models = train_motion_models(task, data[task], caches[task], seed_cfg, ckpt_dir, params[task], progress)
            out[task][seed] = SeedModels(lstm, history, models)
    return out


def motion_inputs(data: VideoSet, cache: dict, task: str, splits=("train", "val")) -> dict[str, tuple[dict, dict]]:
    """Per split of ``cache`` (split -> video -> feature maps): the motion models' per-frame feature vectors
    and each video's class index for ``task``."""
    from cpdyn.dynamics.motion import frame_features

    return {s: ({v: frame_features(m) for v, m in cache[s].items()}, _labels(data.subset(s), task)) for s in splits}


# Every step-4 model trains on one thread (cpdyn.dynamics.run keeps to it): a matrix product's rounding depends on how
# many threads share it, so with this the numbers depend neither on run.fold_processes nor on the machine's core
# count. It is here, in the code the checkpoints' fingerprint covers, so that changing it retrains.
THREADS = 1


@contextlib.contextmanager
def torch_threads(n: int):
    """torch's intra-op threads set to ``n`` inside the block, restored after it."""
    before = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def train_motion_models(
    task, data: VideoSet, cache: dict, cfg: LstmConfig, checkpoint_dir, run_params, progress
) -> dict[str, TrainedModel]:
    """The models of ``lstm.models`` beside the paper's LSTM (their registry entries, ``cpdyn.dynamics.registry``),
    trained for ``task`` on the pooled feature cache with their recipe (``model_registry.recipe_of``; checkpoints in
    ``checkpoint_dir``; None: none): registry name -> ``TrainedModel``."""

    from cpdyn.dynamics.motion import train_motion_model

    trained = {}
    entries = [m for m in map(get_model, cfg.model_list()) if not m.reference]
    if not entries:
        return trained
    inputs = motion_inputs(data, cache, task)
    for entry in entries:
        recipe = recipe_of(cfg, entry.name)
        model, history, epoch = train_motion_model(
            entry.name,
            task,
            inputs["train"],
            inputs["val"],
            **trainer_arguments(entry.name, recipe, train_motion_model),
            checkpoint=entry.file(checkpoint_dir, task) if checkpoint_dir is not None else None,
            run_params={**side_params(run_params, entry.name), "recipe": recipe, "precision": cfg.precision},
            progress=progress if is_main_process() else False,
        )
        trained[entry.name] = TrainedModel(model, history, epoch)
    return trained


def mean_window_accuracy(probs: dict[str, np.ndarray], labels: dict[str, int]) -> float:
    """Per video the share of its windows whose most probable class is the video's, averaged over videos."""
    return float(np.mean([(p.argmax(1) == labels[v]).mean() for v, p in probs.items()]))
