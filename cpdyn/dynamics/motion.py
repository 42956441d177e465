"""Step 4, dynamics models that can read motion, trained beside the paper's LSTM (``cpdyn.dynamics.train``).

The paper's LSTM predicts the next feature map, which the frozen single-frame classifier then reads, so it
can add only what that classifier already sees in one frame. The models here classify from the frozen
extractor's per-frame features directly, at every frame, so that their output at frame t is the robot's
belief at t:

* ``sequence``: a GRU over the frames' pooled features, classifying at every frame from all frames seen so
  far (cross-entropy at every step);
* ``motion``: a classifier of one frame whose input also shows its motion directly: the frame's features and
  their change since the previous frame and the one before (the features' velocity), without memory;
* ``frame``: the control of ``motion``: the same network, initialisation and training with its change inputs
  held at zero, so that it reads one frame's features only. What ``motion`` gains over it is what the
  change inputs add; what both gain over averaging the single-frame network is a better-trained readout.

Both train in seconds on step 4's feature cache. ``frame_probabilities`` runs a model over a video's frames in
any order: step 5's time-order control feeds it the same frames shuffled in time and reversed. A model that
reads motion loses accuracy then; one that reads the garment's outline frame by frame does not.
"""

from __future__ import annotations

import os

import numpy as np
import pandas as pd
import torch
from torch import nn

from cpdyn import stage_files as files
from cpdyn.checkpoints import BestEpoch, TrainingRun, load_checkpoint, load_weights, save_checkpoint
from cpdyn.dynamics import stacked_ops as ops
from cpdyn.dynamics.registry import DYNAMICS_MODELS, check_built, get_model
from cpdyn.errors import CpdynError
from cpdyn.labels import TASK_CLASSES
from cpdyn.training import all_reduce_sum, dist_info, distributed, epoch_batches

POOLED_SIDE = 3  # the feature maps are average-pooled to at most 3 x 3 cells per channel


def frame_features(maps: torch.Tensor) -> torch.Tensor:
    """One video's feature maps ``[T, C, h, w]`` (step 4's cache) as feature vectors ``[T, C * s * s]``,
    average-pooled to at most ``POOLED_SIDE`` cells a side."""
    side = min(POOLED_SIDE, maps.shape[-2], maps.shape[-1])
    return nn.functional.adaptive_avg_pool2d(maps.float(), side).flatten(1).contiguous()


class Standardise(nn.Module):
    """``(x - mean) / std`` per feature, with the training frames' mean and std (``fit``), saved with the model."""

    def __init__(self, in_features: int):
        super().__init__()
        self.register_buffer("mean", torch.zeros(in_features))
        self.register_buffer("std", torch.ones(in_features))

    def fit(self, frames: torch.Tensor) -> None:
        self.mean.copy_(frames.mean(0))
        self.std.copy_(frames.std(0).clamp_min(1e-6))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.mean) / self.std


class SequenceClassifier(nn.Module):
    """A GRU over per-frame feature vectors; logits at every frame from the frames seen so far."""

    kind = "sequence"

    def __init__(self, in_features: int, n_classes: int, hidden: int):
        super().__init__()
        self.in_features, self.hidden = in_features, hidden
        self.norm = Standardise(in_features)
        self.gru = nn.GRU(in_features, hidden, batch_first=True)
        self.out = nn.Linear(hidden, n_classes)

    def forward(self, x: torch.Tensor, state: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """``x`` ``[B, T, D]`` -> (logits ``[B, T, n]``, the state after frame T, to carry on frame by frame)."""
        y, state = self.gru(self.norm(x), state)
        return self.out(y), state

    @staticmethod
    def stacked_forward(p: dict[str, torch.Tensor], x: torch.Tensor) -> torch.Tensor:
        """``forward`` of a stack of M such models (``p``: their state dicts stacked, ``cpdyn.dynamics.stacked``) over
        ``x`` ``[M, B, T, D]``: the logits ``[M, B, T, n]``."""
        x = (x - p["norm.mean"][:, None, None]) / p["norm.std"][:, None, None]
        y = ops.gru(x, p["gru.weight_ih_l0"], p["gru.weight_hh_l0"], p["gru.bias_ih_l0"], p["gru.bias_hh_l0"])
        return ops.linear(y, p["out.weight"], p["out.bias"])


class MotionClassifier(nn.Module):
    """One frame's class from its features and their change over the last one and two frames."""

    kind = "motion"

    def __init__(self, in_features: int, n_classes: int, hidden: int):
        super().__init__()
        self.in_features, self.hidden = in_features, hidden
        self.norm = Standardise(in_features)  # of the features; their changes are scaled alike
        self.mlp = nn.Sequential(nn.Linear(3 * in_features, hidden), nn.ReLU(), nn.Linear(hidden, n_classes))

    def forward(self, x: torch.Tensor, state: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """``x`` ``[B, T, D]``; ``state``: the two frames before (``[B, 2, D]``; the first frame is repeated at
        the start of a video, so its change is zero). Returns (logits ``[B, T, n]``, the last two frames)."""
        x = self.norm(x)
        before = x[:, :1].expand(-1, 2, -1) if state is None else state
        seen = torch.cat([before, x], 1)
        change1 = seen[:, 2:] - seen[:, 1:-1]
        change2 = seen[:, 2:] - seen[:, :-2]
        return self.mlp(torch.cat([x, change1, change2], 2)), seen[:, -2:]


class FrameReadout(MotionClassifier):
    """``MotionClassifier`` with its change inputs held at zero: the same layers (so the same initial weights
    under the same seed) reading one frame's features only."""

    kind = "frame"

    def forward(self, x: torch.Tensor, state: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        x = self.norm(x)
        before = x[:, :1].expand(-1, 2, -1) if state is None else state
        zero = torch.zeros_like(x)
        return self.mlp(torch.cat([x, zero, zero], 2)), torch.cat([before, x], 1)[:, -2:]

    @staticmethod
    def stacked_forward(p: dict[str, torch.Tensor], x: torch.Tensor) -> torch.Tensor:
        """``forward`` of a stack of M readouts (``p``: their state dicts stacked, ``stacked``) over ``x``
        ``[M, B, T, D]``: the logits ``[M, B, T, n]``. The change inputs are zero, so only the frame's columns of
        the first layer contribute (the others' gradient is zero, and Adam leaves them where they started, as in
        ``forward``): a third of the products. ``MotionClassifier`` has no stacked form: its products are large
        enough that a stack of three ran slower on a CPU than the three one after another (1.8 s against 1.2 s
        for 5 epochs at the default sizes: its 4-d elementwise work spills out of the cache)."""
        x = (x - p["norm.mean"][:, None, None]) / p["norm.std"][:, None, None]
        first = ops.linear(x, p["mlp.0.weight"][..., : x.shape[-1]], p["mlp.0.bias"])
        return ops.linear(torch.relu(first), p["mlp.2.weight"], p["mlp.2.bias"])


def build_model(kind: str, in_features: int, n_classes: int, hidden: int) -> nn.Module:
    """A new per-frame dynamics model ``kind`` (its class from the registry, ``cpdyn.dynamics.registry``)."""
    entry = get_model(kind)
    if entry.reference:
        raise CpdynError(f"dynamics model {kind!r} reads windows of feature maps: cpdyn.dynamics.train trains it")
    model = entry.network_class()(in_features, n_classes, hidden)
    check_built(kind, model)
    return model


def _padded(sequences: list[torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
    """(``[B, T_max, D]`` zero-padded, ``[B, T_max]`` mask of the real frames)."""
    x = nn.utils.rnn.pad_sequence(sequences, batch_first=True)
    lengths = torch.tensor([len(s) for s in sequences])
    return x, torch.arange(x.shape[1])[None] < lengths[:, None]


def global_batch_weights(counts: torch.Tensor) -> torch.Tensor | None:
    """Under torchrun, per loss the factor that makes DistributedDataParallel's gradient (the mean of the
    processes' gradients) the gradient of the mean over the whole global batch, where each process's loss is the
    mean over its own ``counts`` frames: ``counts * world / (counts summed over the processes)``. Videos differ in
    length, so the processes' parts of a batch differ in frames, and the plain mean of their means would weigh a
    frame of a short part more. None in one process (the loss is used as it is)."""
    world = dist_info()[1]
    if world == 1:
        return None
    total = counts.double().clone()
    torch.distributed.all_reduce(total)
    return (counts.double() * world / total.clamp_min(1)).float()


def _epoch(model, features, labels, ids, batch_size, seed, epoch, optimiser=None) -> tuple[float, float]:
    """One pass over the videos ``ids`` (training when an optimiser is given, ``model`` then wrapped by
    ``distributed``: each process trains on its share of every batch, and the epoch's tallies are summed over
    the processes): (mean CE per frame, frame accuracy). Padding is masked out of the loss and the accuracy."""
    model.train(optimiser is not None)
    weigh = optimiser is not None and dist_info()[1] > 1  # under torchrun: global_batch_weights
    loss_sum, correct, frames = 0.0, 0, 0
    for idx in epoch_batches(len(ids), batch_size, seed, epoch, shuffle=optimiser is not None):
        batch = [ids[i] for i in idx.tolist()]
        x, mask = _padded([features[v] for v in batch])
        y = torch.tensor([labels[v] for v in batch])[:, None].expand(-1, x.shape[1])
        with torch.set_grad_enabled(optimiser is not None):
            logits, _ = model(x)
            loss = nn.functional.cross_entropy(logits[mask], y[mask])
        n = int(mask.sum())
        if optimiser is not None:
            optimiser.zero_grad()
            (loss * global_batch_weights(torch.tensor([n]))[0] if weigh else loss).backward()
            optimiser.step()
        loss_sum += loss.item() * n
        correct += int((logits.argmax(2)[mask] == y[mask]).sum())
        frames += n
    if optimiser is not None:
        loss_sum, correct, frames = all_reduce_sum([loss_sum, correct, frames])
    return loss_sum / max(frames, 1), correct / max(frames, 1)


def train_motion_model(
    kind: str,
    task: str,
    train: tuple[dict[str, torch.Tensor], dict[str, int]],
    val: tuple[dict[str, torch.Tensor], dict[str, int]],
    *,
    hidden: int,
    epochs: int,
    lr: float,
    batch_size: int,
    seed: int,
    checkpoint: str | os.PathLike | None = None,
    run_params: dict | None = None,
    progress=True,
) -> tuple[nn.Module, pd.DataFrame, int]:
    """Train a ``kind`` model for ``task`` on per-frame feature vectors (``train`` and ``val``: video ->
    ``[T, D]`` features, video -> class index). Adam, cross-entropy at every frame; the epoch with the best
    validation frame accuracy is kept. Returns (model, history, the epoch kept)."""
    features, labels = train
    val_features, val_labels = val
    if not features or not val_features:
        raise CpdynError(f"the {kind} model for {task} needs training and validation videos; check the split")
    torch.manual_seed(seed)
    in_features = next(iter(features.values())).shape[1]
    model = build_model(kind, in_features, len(TASK_CLASSES[task]), hidden)
    model.norm.fit(torch.cat([features[v] for v in sorted(features)]))
    optimiser = torch.optim.Adam(model.parameters(), lr=lr)
    ids, val_ids = sorted(features), sorted(val_features)
    best = BestEpoch()

    run = TrainingRun(
        checkpoint,
        {"kind": kind, "task": task, **(run_params or {})},
        {"model": model, "optimiser": optimiser, "best": best},
        epochs,
        progress,
        desc=f"{kind} {task}",
        postfix=lambda row: {"val_acc": round(row["val_acc"], 3)},
    )
    trainer = distributed(model)  # under torchrun: DDP, gradients averaged over the processes
    for epoch in run.epochs():
        train_loss, train_acc = _epoch(trainer, features, labels, ids, batch_size, seed, epoch, optimiser)
        val_loss, val_acc = _epoch(model, val_features, val_labels, val_ids, batch_size, seed, epoch)
        best.update(val_acc, epoch, model)
        row = {"train_loss": train_loss, "train_acc": train_acc, "val_loss": val_loss, "val_acc": val_acc}
        run.end_epoch(epoch, {"epoch": epoch, **row})
    history = run.history
    if best.model is not None:
        model.load_state_dict(best.model)
    model.eval()
    return model, pd.DataFrame(history), best.epoch


@torch.no_grad()
def frame_probabilities(model: nn.Module, features: torch.Tensor, order: np.ndarray | None = None) -> np.ndarray:
    """Softmax probabilities ``[T, n]`` of one video's frames ``[T, D]`` fed in ``order`` (default: as
    recorded), row i being the model's belief after the i-th frame it was fed."""
    model.eval()
    x = features if order is None else features[torch.as_tensor(order)]
    logits, _ = model(x[None])
    return torch.softmax(logits[0].float(), 1).numpy()


def time_orders(n: int, seed: int, video_index: int) -> dict[str, np.ndarray]:
    """The frame orders of one video for the time-order control: as recorded, shuffled and reversed. Each
    video is shuffled its own way (``seed``, ``video_index``): one permutation for all would keep two videos
    that differ only in the direction of their motion mirror images of each other."""
    return {
        "recorded": np.arange(n),
        "shuffled": np.random.default_rng([seed, video_index]).permutation(n),
        "reversed": np.arange(n)[::-1].copy(),
    }


def save_motion_model(path, model: nn.Module, task: str, history: pd.DataFrame, epoch: int, params: dict) -> None:
    save_checkpoint(
        path,
        model={k: v.cpu() for k, v in model.state_dict().items()},
        kind=model.kind,
        task=task,
        in_features=int(model.in_features),
        hidden=int(model.hidden),
        epoch=int(epoch),
        history=history.to_dict("records"),
        params=params,
    )


def listed_models(lstm_dir) -> dict:
    """A fold's ``models.json`` (the models, tasks and training seeds step 4 wrote there), or {} without one."""
    import json
    from pathlib import Path

    listed = Path(lstm_dir) / files.DYNAMICS_MODELS
    return json.loads(listed.read_text()) if listed.is_file() else {}


def load_trained_models(lstm_dir, task: str, folder=None) -> dict[str, nn.Module]:
    """The models step 4 trained beside the paper's LSTM for ``task`` (``models.json`` of the fold's
    ``lstm_dir`` lists them), of one training seed: read from that seed's ``folder`` (``files.seed_dir``;
    default: the fold's, the first seed's): name -> model; none for a step 4 that wrote no list."""
    names = [k for k in listed_models(lstm_dir).get("models", []) if not get_model(k).reference]
    return {k: load_motion_model(get_model(k).file(folder or lstm_dir, task))[0] for k in names}


def load_motion_model(path) -> tuple[nn.Module, dict]:
    state = load_checkpoint(path, keys=("model", "kind", "task", "in_features", "hidden"), stage="lstm")
    if state["kind"] not in DYNAMICS_MODELS or get_model(state["kind"]).reference or state["task"] not in TASK_CLASSES:
        raise CpdynError(f"checkpoint {path}: not a dynamics model cpdyn builds; write it again: dvc repro -f lstm")
    model = build_model(state["kind"], state["in_features"], len(TASK_CLASSES[state["task"]]), state["hidden"])
    load_weights(model, state, path, "lstm")
    model.eval()
    return model, state
