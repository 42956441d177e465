"""Step 4's models trained as stacks: the training seeds of one model kind as one batched network, their weights
stacked along a leading model dimension (``Stack``; the arithmetic is ``cpdyn.dynamics.stacked_ops`` and each model
class's ``stacked_forward``).

Each member trains as it would alone: its own initial weights (its seed), its own batches (its seed's order),
its own loss and Adam state. The stack's loss is the sum of the members' losses, so a member's gradient is its
own, and Adam works element by element. The members are then unstacked into the ordinary models that step 5
and the stream read (``nn.GRU``), equal to the one-by-one models within float rounding (``tests/test_stacked.py``).
A stack pays where a model's steps are small enough that the number of operations, not their memory traffic,
sets the time: the GRU's recurrence and the frame readout (``benchmarks/bench_stacked.py``; docs/benchmarks.md
has what did not pay: the motion-input model's large products). The paper's LSTMs stack in their own way, each
member through the fused C cell (``paper_lstm.FeatureLSTMStack``)."""

from __future__ import annotations

import os

import numpy as np
import pandas as pd
import torch
from torch import nn

from cpdyn.checkpoints import TrainingRun, member_histories
from cpdyn.dynamics.motion import global_batch_weights
from cpdyn.training import all_reduce_sum, distributed, epoch_batches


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
    order, ``stack`` then wrapped by ``distributed``; evaluation in the recorded order): per member (mean CE per
    frame, frame accuracy), padding masked out."""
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
            weights = global_batch_weights(counts)  # under torchrun: each member's mean over the global batch
            optimiser.zero_grad()
            (losses if weights is None else losses * weights).sum().backward()
            optimiser.step()
        loss_sum += losses.detach().numpy() * counts.numpy()
        correct += ((logits.argmax(3) == y) & mask).sum((1, 2)).numpy()
        frames += counts.numpy()
    if train:  # under torchrun: every process's share of the batches
        loss_sum, correct, frames = (np.array(all_reduce_sum(list(a))) for a in (loss_sum, correct, frames))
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
    from cpdyn.dynamics.motion import build_model
    from cpdyn.errors import CpdynError
    from cpdyn.labels import TASK_CLASSES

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
    trainer = distributed(stack)  # under torchrun: DDP, gradients averaged over the processes
    for epoch in run.epochs():
        train_loss, train_acc = _motion_epoch(trainer, features, labels, ids, batch_size, seeds, epoch, optimiser)
        val_loss, val_acc = _motion_epoch(stack, val_features, val_labels, val_ids, batch_size, seeds, epoch)
        best.update(val_acc, epoch, stack)
        rows = [
            {"train_loss": a, "train_acc": b, "val_loss": c, "val_acc": d}
            for a, b, c, d in zip(train_loss, train_acc, val_loss, val_acc, strict=True)
        ]
        run.end_epoch(epoch, {"epoch": epoch, "members": rows})
    out = []
    for m, (model, history) in enumerate(zip(members, member_histories(run.history, len(seeds)), strict=True)):
        model.load_state_dict(best.model[m] if best.model[m] is not None else stack.member_state(m))
        model.eval()
        out.append((model, history, best.epoch[m]))
    return out
