"""Step 4's models trained as stacks: the training seeds (for the paper's LSTM also the tasks) of one model kind
as one batched network, their weights stacked along a leading model dimension (``Stack``; the arithmetic is
``cpdyn.stacked_ops`` and each model class's ``stacked_forward``).

Each member trains as it would alone: its own initial weights (its seed), its own batches (its seed's order),
its own loss and Adam state. The stack's loss is the sum of the members' losses, so a member's gradient is its
own, and Adam works element by element. The members are then unstacked into the ordinary models that step 5
and the stream read (``nn.GRU``, the LSTM's fused cell), equal to the one-by-one models within float rounding
(``tests/test_stacked.py``). Step 4 is bound by per-operation overhead on a CPU, so a stack of M models costs
about what one costs (``benchmarks/bench_stacked.py``)."""

from __future__ import annotations

import os

import numpy as np
import pandas as pd
import torch
from torch import nn

from cpdyn.checkpoints import TrainingRun
from cpdyn.paper_lstm import FeatureLSTM, stacked_windows, window_index, window_loss
from cpdyn.training import all_reduce_sum, autocast, distributed, epoch_batches, is_main_process


class Stack(nn.Module):
    """M modules of one class with their state dicts stacked along a new first dimension (parameters stay
    parameters, buffers buffers); ``forward`` is the class's ``stacked_forward`` over those stacked tensors."""

    def __init__(self, members: list[nn.Module], forward):
        super().__init__()
        states = [m.state_dict() for m in members]
        params = {name for name, _ in members[0].named_parameters()}
        self.names = list(states[0])
        self.stacked_forward = forward
        for name in self.names:
            value = torch.stack([s[name].detach() for s in states]).clone()
            key = name.replace(".", "__")
            if name in params:
                self.register_parameter(key, nn.Parameter(value))
            else:
                self.register_buffer(key, value)

    def stacked(self) -> dict[str, torch.Tensor]:
        return {name: getattr(self, name.replace(".", "__")) for name in self.names}

    def member_state(self, m: int) -> dict[str, torch.Tensor]:
        """Member ``m``'s state dict (copies, on the CPU)."""
        return {name: v[m].detach().cpu().clone() for name, v in self.stacked().items()}

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.stacked_forward(self.stacked(), x)


class StackBest:
    """Per member the epoch with the best validation score so far and its weights then (``BestEpoch`` for a
    stack); saved in the checkpoint like a module."""

    def __init__(self, n: int):
        self.score, self.epoch, self.model = [-1.0] * n, [0] * n, [None] * n

    def update(self, scores: list[float], epoch: int, stack: Stack) -> None:
        for m, score in enumerate(scores):
            if score > self.score[m]:
                self.score[m], self.epoch[m], self.model[m] = score, epoch, stack.member_state(m)

    def state_dict(self) -> dict:
        return {"score": self.score, "epoch": self.epoch, "model": self.model}

    def load_state_dict(self, state: dict) -> None:
        self.score, self.epoch, self.model = list(state["score"]), list(state["epoch"]), list(state["model"])


def _member_histories(rows: list[dict], n: int) -> list[pd.DataFrame]:
    """The stack's history rows (``{"epoch", ..., "members": [one row per member]}``) as one history per member."""
    shared = lambda row: {k: v for k, v in row.items() if k != "members"}  # noqa: E731
    return [pd.DataFrame([{**shared(row), **row["members"][m]} for row in rows]) for m in range(n)]


# --- the sequence and motion models: one stack per model kind and task, a member per training seed -------------


def _padded_batch(features: dict, labels: dict, batches: list[list[str]]):
    """The videos of each member's batch as ``[M, B, T_max, D]`` (zero-padded to the longest video of any member's
    batch), the mask of the real frames ``[M, B, T_max]`` and each frame's class ``[M, B, T_max]``."""
    t_max = max(len(features[v]) for batch in batches for v in batch)
    x = torch.stack([nn.utils.rnn.pad_sequence([features[v] for v in batch], batch_first=True) for batch in batches])
    if x.shape[2] < t_max:
        x = nn.functional.pad(x, (0, 0, 0, t_max - x.shape[2]))
    lengths = torch.tensor([[len(features[v]) for v in batch] for batch in batches])
    mask = torch.arange(t_max)[None, None] < lengths[:, :, None]
    y = torch.tensor([[labels[v] for v in batch] for batch in batches])[:, :, None].expand(-1, -1, t_max)
    return x, mask, y


def _motion_epoch(stack, features, labels, ids, batch_size, seeds, epoch, optimiser=None) -> tuple[list, list]:
    """One pass of every member over the videos ``ids`` (training with an optimiser, each member in its own seed's
    order; evaluation in the recorded order): per member (mean CE per frame, frame accuracy), padding masked out."""
    train = optimiser is not None
    stack.train(train)
    orders = [epoch_batches(len(ids), batch_size, s, epoch, shuffle=train) for s in seeds]
    n = len(seeds)
    loss_sum, correct, frames = np.zeros(n), np.zeros(n), np.zeros(n)
    for k in range(len(orders[0])):
        x, mask, y = _padded_batch(features, labels, [[ids[i] for i in order[k].tolist()] for order in orders])
        with torch.set_grad_enabled(train):
            logits = stack(x)  # [M, B, T, n]
            ce = nn.functional.cross_entropy(logits.flatten(0, 2), y.flatten(), reduction="none").view(mask.shape)
            counts = mask.sum((1, 2))
            losses = (ce * mask).sum((1, 2)) / counts  # each member's mean over its real frames
        if train:
            optimiser.zero_grad()
            losses.sum().backward()
            optimiser.step()
        loss_sum += losses.detach().numpy() * counts.numpy()
        correct += ((logits.argmax(3) == y) & mask).sum((1, 2)).numpy()
        frames += counts.numpy()
    frames = np.maximum(frames, 1)
    return list(loss_sum / frames), list(correct / frames)


def train_motion_stack(
    kind: str,
    task: str,
    train: tuple[dict[str, torch.Tensor], dict[str, int]],
    val: tuple[dict[str, torch.Tensor], dict[str, int]],
    *,
    seeds: tuple[int, ...],
    hidden: int,
    epochs: int,
    lr: float,
    batch_size: int,
    checkpoint: str | os.PathLike | None = None,
    run_params: dict | None = None,
    progress=True,
) -> list[tuple[nn.Module, pd.DataFrame, int]]:
    """``motion.train_motion_model`` of ``kind`` for ``task`` with every one of ``seeds``, as one stack: per seed
    (model, history, the epoch kept), each model the best validation epoch's, as the one-by-one run keeps it."""
    from cpdyn.errors import CpdynError
    from cpdyn.labels import TASK_CLASSES
    from cpdyn.motion import build_model

    features, labels = train
    val_features, val_labels = val
    if not features or not val_features:
        raise CpdynError(f"the {kind} model for {task} needs training and validation videos; check the split")
    in_features = next(iter(features.values())).shape[1]
    members = []
    for seed in seeds:
        torch.manual_seed(seed)
        model = build_model(kind, in_features, len(TASK_CLASSES[task]), hidden)
        model.norm.fit(torch.cat([features[v] for v in sorted(features)]))
        members.append(model)
    stack = Stack(members, type(members[0]).stacked_forward)
    optimiser = torch.optim.Adam(stack.parameters(), lr=lr)
    ids, val_ids = sorted(features), sorted(val_features)
    best = StackBest(len(seeds))
    run = TrainingRun(
        checkpoint,
        {"kind": kind, "task": task, "seeds": list(seeds), **(run_params or {})},
        {"model": stack, "optimiser": optimiser, "best": best},
        epochs,
        progress,
        desc=f"{kind} {task} ({len(seeds)} seeds)",
        postfix=lambda row: {"val_acc": round(float(np.mean([m["val_acc"] for m in row["members"]])), 3)},
    )
    for epoch in run.epochs():
        train_loss, train_acc = _motion_epoch(stack, features, labels, ids, batch_size, seeds, epoch, optimiser)
        val_loss, val_acc = _motion_epoch(stack, val_features, val_labels, val_ids, batch_size, seeds, epoch)
        best.update(val_acc, epoch, stack)
        rows = [
            {"train_loss": a, "train_acc": b, "val_loss": c, "val_acc": d}
            for a, b, c, d in zip(train_loss, train_acc, val_loss, val_acc, strict=True)
        ]
        run.end_epoch(epoch, {"epoch": epoch, "members": rows})
    out = []
    for m, (model, history) in enumerate(zip(members, _member_histories(run.history, len(seeds)), strict=True)):
        model.load_state_dict(best.model[m] if best.model[m] is not None else stack.member_state(m))
        model.eval()
        out.append((model, history, best.epoch[m]))
    return out


# --- the paper's LSTM: one stack of every task and training seed ----------------------------------------------


class WindowSource:
    """One task's cached feature maps as one tensor ``[frames, C, h, w]`` with the first frame of every window, so
    that a batch of windows (and the frame each one predicts) is one indexing operation."""

    def __init__(self, cache: dict[str, torch.Tensor], windows: list[tuple[str, int]]):
        videos = list(dict.fromkeys(v for v, _ in windows)) or list(cache)
        offsets, start = {}, 0
        for v in videos:
            offsets[v], start = start, start + len(cache[v])
        self.frames = torch.cat([cache[v] for v in videos]) if videos else torch.zeros(0)
        self.starts = torch.tensor([offsets[v] + t for v, t in windows], dtype=torch.long)

    def batch(self, idx: torch.Tensor, window: int) -> tuple[torch.Tensor, torch.Tensor]:
        first = self.starts[idx]
        return self.frames[first[:, None] + torch.arange(window)], self.frames[first + window]


def _window_labels(videos, task: str, windows: list[tuple[str, int]]) -> torch.Tensor:
    """The class of each window's video for ``task``."""
    label = dict(zip(videos.videos["video_id"], videos.labels(task).tolist(), strict=True))
    return torch.tensor([label[v] for v, _ in windows], dtype=torch.long)


def _lstm_epoch(model, sources, classify, labels, members, *, cfg, epoch, optimiser, progress, desc):
    """One epoch of every member's LSTM over its split's windows (``sources``, ``labels``: per task), training
    with an ``optimiser`` (each member in its seed's order) or evaluating: per member the split's summed
    (loss, sum-MSE, CE) and its correct windows."""
    from cpdyn.progress import bar

    train = optimiser is not None
    model.train(train)
    n_windows = len(next(iter(sources.values())).starts)
    orders = [epoch_batches(n_windows, cfg.batch_size, seed, epoch, shuffle=train) for _, seed in members]
    sums, correct = np.zeros((len(members), 3)), np.zeros(len(members))
    for k in bar(range(len(orders[0])), desc=desc, unit="batch", leave=False, progress=progress):
        picked = [sources[task].batch(order[k], cfg.window) for (task, _), order in zip(members, orders, strict=True)]
        inputs = torch.stack([p[0] for p in picked])
        targets = torch.stack([p[1] for p in picked])
        y = [labels[task][order[k]] for (task, _), order in zip(members, orders, strict=True)]
        with torch.set_grad_enabled(train), autocast(cfg.precision, inputs.device):
            pred = model(inputs)
            logits = [classify[task](pred[m]) for m, (task, _) in enumerate(members)]
        losses = [window_loss(pred[m], targets[m], logits[m], y[m], cfg.ce_weight) for m in range(len(members))]
        if train:
            optimiser.zero_grad(set_to_none=True)
            sum(loss for loss, _, _ in losses).backward()
            optimiser.step()
        for m, (loss, sum_mse, ce) in enumerate(losses):
            sums[m] += np.array([loss.item(), sum_mse.item(), ce.item()]) * len(y[m])
            correct[m] += int((logits[m].argmax(1) == y[m]).sum())
    return sums, correct


def train_lstm_stack(
    nets: dict,
    data: dict,
    caches: dict,
    cfg,
    members: list[tuple[str, int]],
    *,
    checkpoint: str | os.PathLike | None = None,
    run_params: dict | None = None,
    progress=True,
) -> list[tuple[FeatureLSTM, pd.DataFrame]]:
    """``dynamics.train_lstm`` (the cached scheme) of every (task, seed) of ``members`` as one stack: ``nets``,
    ``data`` and ``caches`` per task (the frozen extractor, its videos, split -> video -> feature maps). Each
    member starts from its seed's weights, takes its seed's batches, and keeps its last epoch, as the one-by-one
    run does. Returns per member (the LSTM, its history)."""
    from cpdyn.frozen_head import frozen_classifier
    from cpdyn.model_registry import reference

    tasks = list(dict.fromkeys(t for t, _ in members))
    c, h, w = next(iter(caches[tasks[0]]["train"].values())).shape[1:]
    classify = {t: frozen_classifier(nets[t], t, (c, h, w)) for t in tasks}
    lstms = []
    for _, seed in members:
        torch.manual_seed(seed)
        lstms.append(FeatureLSTM(h * w))
    stack = Stack(lstms, stacked_windows).to(next(nets[tasks[0]].parameters()).device)
    optimiser = torch.optim.Adam(stack.parameters(), lr=cfg.lr)
    scheduler = torch.optim.lr_scheduler.StepLR(optimiser, step_size=cfg.step_size, gamma=cfg.gamma)
    split_data = {}
    for split in ("train", "val"):
        videos = {t: data[t].subset(split) for t in tasks}
        lengths = {t: {v: len(videos[t].inputs[v]) for v in videos[t].videos["video_id"]} for t in tasks}
        windows = {t: window_index(lengths[t], cfg.window) for t in tasks}
        split_data[split] = (
            {t: WindowSource(caches[t][split], windows[t]) for t in tasks},
            {t: _window_labels(videos[t], t, windows[t]) for t in tasks},
            len(windows[tasks[0]]),
        )
    model = distributed(stack)
    progress = progress if is_main_process() else False
    run = TrainingRun(
        checkpoint,
        {"lstm": cfg.recipe(reference().name), "members": [list(m) for m in members], **(run_params or {})},
        {"model": stack, "optimiser": optimiser, "scheduler": scheduler},
        cfg.epochs,
        progress,
        desc=f"LSTM ({len(members)} models)",
        postfix=lambda row: {"val_acc": round(float(np.mean([m["val_acc"] for m in row["members"]])), 3)},
    )
    elements = c * h * w
    for epoch in run.epochs():
        rows = [{} for _ in members]
        for split, module, optim in (("train", model, optimiser), ("val", stack, None)):
            sources, labels, n = split_data[split]
            sums, correct = _lstm_epoch(
                module,
                sources,
                classify,
                labels,
                members,
                cfg=cfg,
                epoch=epoch,
                optimiser=optim,
                progress=progress,
                desc=f"{split} {epoch}",
            )
            if optim is not None:  # under torchrun each process saw its shard of the training windows
                flat = all_reduce_sum([*sums.ravel().tolist(), *correct.tolist()])
                sums, correct = np.array(flat[: sums.size]).reshape(sums.shape), np.array(flat[sums.size :])
            n = max(n, 1)
            for m, row in enumerate(rows):
                row.update(
                    {
                        f"{split}_loss": sums[m, 0] / n,
                        f"{split}_sum_mse": sums[m, 1] / n,
                        f"{split}_mse_per_element": sums[m, 1] / n / elements,
                        f"{split}_ce": sums[m, 2] / n,
                        f"{split}_acc": correct[m] / n,
                    }
                )
        lr = optimiser.param_groups[0]["lr"]
        scheduler.step()
        run.end_epoch(epoch, {"epoch": epoch, "lr": lr, "members": rows})
    out = []
    for m, (lstm, history) in enumerate(zip(lstms, _member_histories(run.history, len(members)), strict=True)):
        lstm.load_state_dict(stack.member_state(m))
        lstm.to(next(nets[members[m][0]].parameters()).device).eval()
        out.append((lstm, history))
    return out
