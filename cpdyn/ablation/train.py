"""Step 3's training: one grid cell trained on its fold (``train_classifier``: a plain epoch loop over
``train_one_epoch`` and ``evaluate``), its test predictions, and the resumable runs of the grid and of
the learning curve (``run_config``, ``train_cells``)."""

from __future__ import annotations

import dataclasses
import hashlib
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
import torch
from torch import nn

from cpdyn.ablation.grid import GridPlan, RunSpec
from cpdyn.augment import Augment, augment_batch, batch_generator
from cpdyn.checkpoints import BestEpoch, TrainingRun, code_files, result_sources, resume, save_checkpoint
from cpdyn.config import AblationConfig, TrainConfig
from cpdyn.frames import TASK_CLASSES, Frames, VideoSet, drop_number, load_videos, model_input
from cpdyn.metrics import ConfusionCounts, confusion_from_predictions
from cpdyn.models import GarmentNet, stem_for
from cpdyn.progress import bar
from cpdyn.training import (
    all_reduce_sum,
    autocast,
    device_of,
    dist_info,
    distributed,
    epoch_batches,
    is_main_process,
    pick_device,
)
from cpdyn.weights import build_model


def make_optimiser(params, cfg: TrainConfig) -> torch.optim.Optimizer:
    """``cfg.optimiser`` (sgd, adam or adamw: ``TrainConfig`` checks it) over ``params``."""
    if cfg.optimiser == "sgd":
        return torch.optim.SGD(params, lr=cfg.lr, momentum=cfg.momentum, weight_decay=cfg.weight_decay)
    # the fused kernel: one pass over all parameters, 26 % less time per AlexNet batch on the CPU
    kind = torch.optim.AdamW if cfg.optimiser == "adamw" else torch.optim.Adam
    return kind(params, lr=cfg.lr, weight_decay=cfg.weight_decay, fused=True)


def make_schedule(optimiser: torch.optim.Optimizer, cfg: TrainConfig, steps_per_epoch: int):
    """The learning-rate schedule, stepped after every batch: ``constant`` (None) or ``onecycle`` (torch's
    OneCycleLR up to ``cfg.lr`` over the run's ``epochs * steps_per_epoch`` steps)."""
    if cfg.schedule == "constant":
        return None
    return torch.optim.lr_scheduler.OneCycleLR(
        optimiser, max_lr=cfg.lr, total_steps=max(1, cfg.epochs * steps_per_epoch)
    )


def frame_loss(logits: dict[str, torch.Tensor], labels: dict[str, torch.Tensor]) -> torch.Tensor:
    return sum(nn.functional.cross_entropy(logits[t].float(), labels[t]) for t in logits)


# an inference batch holds at most this many pixels (128 frames at 64 px): at the paper's 256 px, 8 frames, so that
# validation and test passes do not set the stage's peak memory
INFERENCE_PIXELS = 128 * 64 * 64


def inference_batch(side: int) -> int:
    """The frames of an inference batch at ``side`` x ``side`` pixels: ``INFERENCE_PIXELS``' worth, 1 to 128."""
    return max(1, min(128, INFERENCE_PIXELS // (side * side)))


@torch.no_grad()
def predict_frames(net: GarmentNet, x: Frames | torch.Tensor, precision: str) -> dict[str, np.ndarray]:
    """Softmax probabilities per task for frames ``x`` ``[N, C, S, S]``, in batches of ``inference_batch``."""
    net.eval()
    device = device_of(net)
    batch_size = inference_batch(x.shape[-1])
    out: dict[str, list[np.ndarray]] = {t: [] for t in net.tasks}
    for i in range(0, len(x), batch_size):
        xb = model_input(x[i : i + batch_size], device).contiguous(memory_format=torch.channels_last)
        with autocast(precision, device):
            logits = net(xb)
        for t, v in logits.items():
            out[t].append(torch.softmax(v.float(), 1).cpu().numpy())
    return {
        t: np.concatenate(v) if v else np.zeros((0, n))
        for (t, v), n in zip(out.items(), net.tasks.values(), strict=True)
    }


def evaluate(
    net: GarmentNet, x: Frames | torch.Tensor, labels: dict[str, torch.Tensor], precision: str
) -> dict[str, float]:
    """Loss and accuracy per task of ``net`` on frames ``x`` (``{task}_loss``, ``{task}_acc``)."""
    probs = predict_frames(net, x, precision)
    row = {}
    for t, p in probs.items():
        y = labels[t].numpy()
        row[f"{t}_loss"] = (
            float(-np.log(np.clip(p[np.arange(len(y)), y], 1e-12, None)).mean()) if len(y) else float("nan")
        )
        row[f"{t}_acc"] = float((p.argmax(1) == y).mean()) if len(y) else float("nan")
    return row


def train_one_epoch(
    net: GarmentNet,
    model: nn.Module,
    optimiser: torch.optim.Optimizer,
    x: Frames,
    labels: dict[str, torch.Tensor],
    *,
    cfg: TrainConfig,
    augment: Augment,
    epoch: int,
    schedule=None,
    progress=True,
) -> dict:
    """One pass over the training frames ``x`` in the seeded batches of ``(cfg.seed, epoch)``, each augmented
    on the fly; ``model`` is ``net`` or its DDP wrapper. Returns the epoch's training loss and accuracies
    (summed over processes under torchrun)."""
    net.train()
    device = device_of(net)
    depth = net.modality == "depth"
    loss_sum, seen, correct = 0.0, 0, {t: 0 for t in net.tasks}
    batches = epoch_batches(len(x), cfg.batch_size, cfg.seed, epoch)
    for b, idx in enumerate(bar(batches, desc=f"epoch {epoch}", unit="batch", leave=False, progress=progress)):
        xb = model_input(x[idx], device)
        if augment.active:
            xb = augment_batch(xb, augment, batch_generator(cfg.seed, epoch, b), depth)
        with autocast(cfg.precision, device):
            logits = model(xb)
        yb = {t: labels[t][idx].to(device) for t in net.tasks}
        loss = frame_loss(logits, yb)
        optimiser.zero_grad(set_to_none=True)
        loss.backward()
        optimiser.step()
        if schedule is not None:
            schedule.step()
        loss_sum += loss.item() * len(idx)
        seen += len(idx)
        for t in net.tasks:
            correct[t] += int((logits[t].argmax(1) == yb[t]).sum())
    tally = all_reduce_sum([loss_sum, seen, *correct.values()])
    loss_sum, seen, correct = tally[0], tally[1], dict(zip(correct, tally[2:], strict=True))
    return {"train_loss": loss_sum / seen, **{f"train_{t}_acc": correct[t] / seen for t in net.tasks}}


def train_classifier(
    net: GarmentNet,
    train: VideoSet,
    val: VideoSet,
    cfg: TrainConfig,
    *,
    checkpoint: str | os.PathLike | None = None,
    run_params: dict | None = None,
    progress: bool = True,
    stop_after_epoch: int | None = None,
) -> pd.DataFrame:
    """Train ``net`` on the frames of ``train`` (cross-entropy summed over its tasks, ``cfg.optimiser``).

    Returns the history (one row per epoch, train and validation loss/accuracy per task). With a
    ``checkpoint`` path, every epoch is saved and a rerun with the same params resumes after the
    last saved epoch. ``stop_after_epoch`` simulates an interruption (tests).
    """
    x, labels, _ = train.frames(net.tasks)
    vx, vlabels, _ = val.frames(net.tasks)
    labels = {t: labels[t] for t in net.tasks}
    vlabels = {t: vlabels[t] for t in net.tasks}
    optimiser = make_optimiser([p for p in net.parameters() if p.requires_grad], cfg)
    schedule = make_schedule(optimiser, cfg, len(epoch_batches(len(x), cfg.batch_size, cfg.seed, 1)))
    best = BestEpoch()  # the epoch with the best validation accuracy (mean over tasks)
    augment = Augment(cfg.augment_rotate_deg, cfg.augment_flip, cfg.augment_scale, cfg.augment_depth_noise)
    model = distributed(net)
    progress = progress if is_main_process() else False
    run_params = {"train": asdict(cfg), **(run_params or {})}
    run = TrainingRun(
        checkpoint,
        run_params,
        {"model": net, "optimiser": optimiser, "best": best, **({"scheduler": schedule} if schedule else {})},
        cfg.epochs,
        progress,
        desc=run_params.get("name", "train"),
        postfix=lambda row: {k: round(v, 3) for k, v in row.items() if k.startswith("val_") and k.endswith("acc")},
    )
    for epoch in run.epochs():
        row = {"epoch": epoch}
        row.update(
            train_one_epoch(
                net,
                model,
                optimiser,
                x,
                labels,
                cfg=cfg,
                augment=augment,
                epoch=epoch,
                schedule=schedule,
                progress=progress,
            )
        )
        row.update({f"val_{k}": v for k, v in evaluate(net, vx, vlabels, cfg.precision).items()})
        best.update(float(np.mean([row[f"val_{t}_acc"] for t in net.tasks])) if len(vx) else float(epoch), epoch, net)
        run.end_epoch(epoch, row)
        if stop_after_epoch is not None and epoch >= stop_after_epoch:
            break
    chosen = run.history[-1]["epoch"] if run.history else 0
    if cfg.select_epoch == "best" and best.model is not None:
        net.load_state_dict(best.model)
        chosen = best.epoch
    out = pd.DataFrame(run.history)
    if len(out):
        out["selected"] = out["epoch"] == chosen
    return out


@dataclass
class RunResult:
    spec: RunSpec
    history: pd.DataFrame
    predictions: pd.DataFrame  # one row per test frame: video_id, frame index, task, actual, predicted, p_<class>
    confusion: dict[str, ConfusionCounts] = field(default_factory=dict)
    net: GarmentNet | None = None
    train_flops: float = float("nan")  # training and validation, counted (training_flops)
    seconds: float = float("nan")  # wall time of the training and the test predictions (the run that trained it)


def frame_flops(net: GarmentNet, side: int) -> float:
    """FLOPs of one forward pass of ``net`` over one ``side`` x ``side`` frame (``torch.utils.flop_counter``)."""
    from torch.utils.flop_counter import FlopCounterMode

    was_training = net.training
    net.eval()
    x = torch.zeros(1, net.in_channels, side, side, device=device_of(net))
    with FlopCounterMode(display=False) as counter, torch.no_grad():
        net(x)
    net.train(was_training)
    return float(counter.get_total_flops())


def training_flops(forward: float, train_frames: int, val_frames: int, epochs: int) -> float:
    """A run's training cost: each epoch a forward and a backward pass (twice the forward's FLOPs) over every
    training frame, and a forward pass over every validation frame."""
    return forward * epochs * (3 * train_frames + val_frames)


def frame_predictions(net: GarmentNet, data: VideoSet, precision: str) -> pd.DataFrame:
    """Per-frame predictions of ``net`` on ``data`` (long format: one row per frame and task)."""
    x, labels, video_ids = data.frames(net.tasks)
    probs = predict_frames(net, x, precision)
    index = np.concatenate([data.frame_index(v) for v in data.videos["video_id"]]) if len(x) else np.zeros(0, int)
    rows = []
    for t, p in probs.items():
        classes = TASK_CLASSES[t]
        df = pd.DataFrame(
            {
                "video_id": video_ids,
                "frame_index": index,
                "task": t,
                "actual": [classes[i] for i in labels[t].numpy()],
                "predicted": [classes[i] for i in p.argmax(1)],
            }
        )
        for j, c in enumerate(classes):
            df[f"p_{c}"] = p[:, j]
        rows.append(df)
    return as_prediction_dtypes(pd.concat(rows, ignore_index=True))


def training_subset(data: VideoSet, train_drops: int, frame_stride: int, test_stride: int) -> VideoSet:
    """``data`` with its training split cut down: the first ``train_drops`` training videos of each garment
    (in drop order; 0 keeps all), every ``frame_stride``-th frame of each training and validation video
    (validation picks the best epoch; at 10 Hz neighbouring frames are alike) and every ``test_stride``-th
    frame of each test video (1: whole)."""
    videos = data.videos
    if train_drops:
        train = videos[videos["split"] == "train"].assign(_drop=lambda v: v["video_id"].map(drop_number))
        keep = set(train.sort_values(["garment", "_drop"]).groupby("garment").head(train_drops)["video_id"])
        videos = videos[(videos["split"] != "train") | videos["video_id"].isin(keep)].reset_index(drop=True)
    inputs = {v: data.inputs[v] for v in videos["video_id"]}
    strides = {}
    for v, split in zip(videos["video_id"], videos["split"], strict=True):
        stride = test_stride if split == "test" else frame_stride
        if stride > 1:
            inputs[v] = inputs[v][::stride]
            strides[v] = stride * data.stride.get(v, 1)
    return VideoSet(videos, inputs, strides)


def _code_record(backbone: str) -> dict[str, str]:
    """Of the code that can change what this module trains for a cell of ``backbone`` (``result_sources``), file by
    file (``code_files``), the backbone registry's module as what that backbone runs of it
    (``models.code_record``): a cell's checkpoint is not resumed by other code, a rerun names the files that
    changed, a new param of another stage retrains nothing, and another backbone's edit retrains nothing."""
    from cpdyn.models import code_record

    shared = [s for s in result_sources(__name__) if not (isinstance(s, Path) and s.name == "models.py")]
    return {**code_files(*shared), **code_record(backbone)}


def data_fingerprint(videos_csv, segment_dir) -> str:
    """sha256 over the video table and every segmented video: checkpoints of other data are not reused."""
    h = hashlib.sha256(Path(videos_csv).read_bytes())
    for path in sorted(Path(segment_dir).glob("*.npz")):
        h.update(path.name.encode())
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


def run_config(
    spec: RunSpec,
    cfg: TrainConfig,
    *,
    videos_csv,
    segment_dir,
    val_garments: int,
    checkpoint_dir: str | os.PathLike | None,
    keep_model: bool = True,
    fingerprint: str | None = None,
    device: str,
    progress: bool = True,
) -> RunResult:
    """Train one grid cell on its fold, with its own seed (``spec.seed`` replaces ``cfg.seed``), and predict every
    frame of the unseen (test) garments.

    With a ``checkpoint_dir``, training is saved every epoch (``{name}.pt``) and a finished run
    leaves ``{name}.done.pt`` (history, predictions and, with ``keep_model``, the weights), so a
    rerun with the same params and data resumes where it stopped and skips finished cells.
    """
    cfg = dataclasses.replace(cfg, seed=spec.seed)
    run_params = {
        "name": spec.name,
        "spec": asdict(spec),
        "val_garments": val_garments,
        "train": asdict(cfg),
        "data": fingerprint or data_fingerprint(videos_csv, segment_dir),
        "code": _code_record(spec.backbone),
    }
    ckpt = Path(checkpoint_dir) / f"{spec.name}.pt" if checkpoint_dir else None
    done = Path(checkpoint_dir) / f"{spec.name}.done.pt" if checkpoint_dir else None
    finished = _finished_run(spec, resume(done, run_params), keep_model)
    if finished is not None:
        return finished
    data = load_videos(
        videos_csv,
        segment_dir,
        spec.modality,
        depth_input=spec.depth_input,
        fold=spec.fold,
        val_garments=val_garments,
    )
    data = training_subset(data, spec.train_drops, spec.frame_stride, spec.test_stride)
    net = cell_network(spec, device)
    side = next(iter(data.inputs.values())).shape[-1]
    flops = training_flops(frame_flops(net, side), *_frame_counts(data), cfg.epochs)
    start = time.perf_counter()
    history = train_classifier(
        net, data.subset("train"), data.subset("val"), cfg, checkpoint=ckpt, run_params=run_params, progress=progress
    )
    pred = frame_predictions(net, data.subset("test"), cfg.precision)
    seconds = time.perf_counter() - start
    if done is not None:
        net = net.cpu()
        save_checkpoint(
            done,
            params=run_params,
            history=history.to_dict("records"),
            predictions=pred.to_dict("list"),
            model=net.state_dict() if keep_model else None,
            train_flops=flops,
            seconds=seconds,
        )
        if is_main_process():
            ckpt.unlink(missing_ok=True)
    confusion = {t: confusion_from_predictions(pred, t) for t in spec.tasks}
    return RunResult(spec, history, pred, confusion, net if keep_model else None, flops, seconds)


def cell_network(spec: RunSpec, device: str) -> GarmentNet:
    """A grid cell's untrained network: ``spec``'s backbone, input, heads and weights, initialised with
    ``spec.seed``, channels-last on ``device``."""
    net = build_model(
        spec.backbone,
        spec.modality,
        {t: len(TASK_CLASSES[t]) for t in spec.tasks},
        spec.weights,
        spec.head,
        seed=spec.seed,
        depth_input=spec.depth_input,
        pool=spec.pool,
    )
    return net.to(pick_device(device), memory_format=torch.channels_last)


def _frame_counts(data: VideoSet) -> tuple[int, int]:
    """The training and validation frames of ``data``."""
    split = dict(zip(data.videos["video_id"], data.videos["split"], strict=True))
    count = lambda name: sum(len(x) for v, x in data.inputs.items() if split[v] == name)
    return count("train"), count("val")


def every_test_frame(result: RunResult, *, videos_csv, segment_dir, val_garments: int, precision: str, device: str):
    """``result``'s network (kept) tested on every frame of its fold's unseen garments: the grid's cell as the
    extractor of that fold, trained once, on the grid's terms (which are then the extractor's)."""
    spec = dataclasses.replace(result.spec, test_stride=1)
    data = load_videos(
        videos_csv, segment_dir, spec.modality, depth_input=spec.depth_input, fold=spec.fold, val_garments=val_garments
    )
    net = result.net.to(pick_device(device), memory_format=torch.channels_last)
    pred = frame_predictions(net, data.subset("test"), precision)
    confusion = {t: confusion_from_predictions(pred, t) for t in spec.tasks}
    return RunResult(spec, result.history, pred, confusion, net.cpu(), result.train_flops, result.seconds)


def _finished_run(spec: RunSpec, state: dict | None, keep_model: bool) -> RunResult | None:
    """The result a finished run's checkpoint holds (None when there is none, or it lacks the weights needed)."""
    if state is None or (state.get("model") is None and keep_model):
        return None
    net = None
    if state.get("model") is not None:
        tasks = {t: len(TASK_CLASSES[t]) for t in spec.tasks}
        net = GarmentNet(
            spec.backbone, spec.modality, tasks, spec.head, spec.depth_input, spec.pool, stem_for(spec.weights)
        )
        net.load_state_dict(state["model"])
    pred = as_prediction_dtypes(pd.DataFrame(state["predictions"]))
    history = pd.DataFrame(state["history"])
    confusion = {t: confusion_from_predictions(pred, t) for t in spec.tasks}
    flops, seconds = state.get("train_flops", float("nan")), state.get("seconds", float("nan"))
    return RunResult(spec, history, pred, confusion, net, flops, seconds)


def as_prediction_dtypes(pred: pd.DataFrame) -> pd.DataFrame:
    """``pred`` with its probabilities in float32, as the network computed them: a finished run read back from
    its checkpoint (float64 after the round trip through plain data) then writes the same bytes as the run that
    trained in this process, and a stage rerun after some of its cells are retrained gives the same files."""
    return pred.astype({c: np.float32 for c in pred.columns if c.startswith("p_")})


def train_cells(
    cfg: AblationConfig, grid_plan: GridPlan, *, videos_csv, segment_dir, checkpoint_dir, progress=True, device: str
) -> tuple[list[RunResult], list[RunResult], tuple[str, str], list[RunResult], list[RunResult]]:
    """Every training run of the stage: the grid on the first fold (every cell on the same terms,
    ``grid_frame_stride`` and ``grid_epochs``, each backbone at its own rate, ``backbone_lr``: Tables 1 and 2);
    the extractor, the candidate cell of the grid (``select``, or with ``best`` the cells of ``extractors``)
    with the best validation score, then trained on every other fold on the extractor's terms
    (``frame_stride``, ``epochs``: the same whichever cell won; where they equal the grid's, the grid's cell is
    the first fold's extractor, tested again on every frame); and the learning curve's runs of it. Returns (the
    grid's runs, every seed of each, the extractor's runs (one per fold with the first seed, and on the first
    fold one per seed of the grid), the chosen (backbone, modality), the learning curve's runs (the first
    seed), the candidates' runs in the grid). Under torchrun every process trains every run together (DDP), one
    after another."""
    from cpdyn.ablation.grid import choose_extractor, first_seed, fold_runs

    train, folds, grid, cells = grid_plan.train, grid_plan.folds, grid_plan.grid, grid_plan.cells
    folders = {"videos_csv": videos_csv, "segment_dir": segment_dir, "checkpoint_dir": checkpoint_dir}
    shared = {"progress": progress, "device": device, "backbone_lr": grid_plan.backbone_lr}
    screen = dataclasses.replace(train, epochs=cfg.grid_epochs)  # the grid's terms, alike for every cell
    keep = {s for s in grid if (s.backbone, s.modality) in cells}  # a candidate's weights: it may be the extractor
    results = _run_cells(cfg, screen, grid, keep, folders, **shared, desc="ablation grid")
    tried = [r for r in results if r.spec in keep]
    selected = choose_extractor(tried)
    same_terms = (cfg.frame_stride, cfg.epochs) == (cfg.grid_frame_stride, cfg.grid_epochs)
    extracted = []
    if same_terms:  # the grid's cells of the winner (every seed) are the first fold's extractor
        extracted += [
            every_test_frame(
                winner,
                videos_csv=videos_csv,
                segment_dir=segment_dir,
                val_garments=cfg.val_garments,
                precision=train.precision,
                device=device,
            )
            for winner in tried
            if (winner.spec.backbone, winner.spec.modality) == selected
        ]
    others = fold_runs(grid, [selected], folds[1:] if same_terms else folds, cfg.frame_stride)
    extracted += _run_cells(cfg, train, others, set(others), folders, **shared, desc=f"{'-'.join(selected)}")
    chosen = [s for s in first_seed([r.spec for r in extracted]) if s.fold == folds[0]]
    runs = [dataclasses.replace(s, train_drops=n) for n in grid_plan.learning_curve for s in chosen]
    curve = _run_cells(cfg, train, runs, set(), folders, **shared, desc="learning curve")
    return results, extracted, selected, curve, tried


def _run_cells(
    cfg: AblationConfig,
    train: TrainConfig,
    specs: list,
    keep: set,
    folders: dict,
    *,
    progress,
    device,
    backbone_lr: dict[str, float],
    desc,
) -> list[RunResult]:
    """``run_config`` of every spec in turn (each backbone at its own rate, ``backbone_lr``; the weights kept
    for those in ``keep``), one progress bar."""
    from cpdyn.ablation.grid import cell_train_config

    fingerprint = data_fingerprint(folders["videos_csv"], folders["segment_dir"])
    results = []
    for spec in bar(specs, progress if is_main_process() else False, desc=desc, unit="run"):
        results.append(
            run_config(
                spec,
                cell_train_config(train, spec.backbone, backbone_lr),
                **folders,
                val_garments=cfg.val_garments,
                keep_model=spec in keep,
                fingerprint=fingerprint,
                device=device,
                progress=progress,
            )
        )
        if dist_info()[1] > 1:
            torch.distributed.barrier()
    return results
