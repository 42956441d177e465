"""Step 3, backbone/modality ablation: single-frame shape and weight classification.

One function trains any backbone x modality x task set (``train_classifier``); ``run_config``
adds the data, the evaluation on the unseen garments and the checkpoints; the notebook loops
over the grid from ``params.yaml``. Tables are laid out as the paper's Table 1 (shape) and
Table 2 (weight): per-class accuracy (recall, %) and its average over classes.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
import torch
from torch import nn

from cpdyn.atomic import write_csv, write_json
from cpdyn.augment import Augment, augment_batch, batch_generator
from cpdyn.checkpoints import BestEpoch, code_fingerprint, result_sources, resume, run_epochs, save_checkpoint
from cpdyn.config import AblationConfig, TrainConfig, pick
from cpdyn.errors import ParamError
from cpdyn.frames import TASK_CLASSES, VideoSet, load_videos
from cpdyn.labels import SHAPE_ABBREV
from cpdyn.metrics import ConfusionCounts, accuracy_row
from cpdyn.models import GarmentNet, build_model
from cpdyn.progress import bar
from cpdyn.training import (
    all_reduce_sum,
    autocast,
    device_of,
    distributed,
    epoch_batches,
    is_main_process,
    pick_device,
)

BACKBONE_TITLES = {"alexnet": "AlexNet", "vgg16": "VGG16", "resnet18": "ResNet18"}
TABLE_COLUMNS = {"shape": [SHAPE_ABBREV[s] for s in TASK_CLASSES["shape"]], "weight": ["Light", "Medium", "Heavy"]}

# The paper's Table 1 (shape) and Table 2 (weight): per-class accuracy %, then the average.
PAPER_TABLES = {
    "shape": {
        ("alexnet", "depth"): [57.0, 13.0, 71.0, 47.0, 50.0, 47.6],
        ("alexnet", "rgb"): [18.0, 13.0, 0.0, 0.0, 0.0, 6.2],
        ("vgg16", "depth"): [25.0, 18.0, 35.0, 20.0, 25.0, 24.6],
        ("vgg16", "rgb"): [9.0, 14.0, 20.0, 7.0, 11.0, 12.2],
        ("resnet18", "depth"): [6.0, 10.0, 51.0, 69.0, 5.0, 28.2],
        ("resnet18", "rgb"): [16.0, 1.0, 2.0, 81.0, 14.0, 22.8],
    },
    "weight": {
        ("alexnet", "depth"): [72.0, 18.0, 55.0, 48.3],
        ("alexnet", "rgb"): [82.0, 14.0, 7.0, 34.3],
        ("vgg16", "depth"): [40.0, 48.0, 31.0, 39.7],
        ("vgg16", "rgb"): [38.0, 3.0, 100.0, 47.0],
        ("resnet18", "depth"): [51.0, 6.0, 47.0, 34.7],
        ("resnet18", "rgb"): [41.0, 5.0, 10.0, 18.7],
    },
}


def make_optimiser(params, cfg: TrainConfig) -> torch.optim.Optimizer:
    if cfg.optimiser == "sgd":
        return torch.optim.SGD(params, lr=cfg.lr, momentum=cfg.momentum)
    if cfg.optimiser == "adam":
        # the fused kernel: one pass over all parameters, 26 % less time per AlexNet batch on the CPU
        return torch.optim.Adam(params, lr=cfg.lr, fused=True)
    raise ParamError(f"optimiser {cfg.optimiser!r}: use sgd or adam (params.yaml ablation.optimiser)")


@dataclass(frozen=True)
class RunSpec:
    """One cell of the ablation grid: a backbone, a modality, the tasks one network learns, a fold."""

    backbone: str
    modality: str
    tasks: tuple[str, ...]
    fold: int = 1
    weights: str = "none"
    head: str = "paper"
    depth_input: str = "paper"  # paper (depth / full scale) | garment (relative to the garment's median depth)
    train_drops: int = 0  # training drops per garment: 0 = all (a learning curve uses fewer)
    frame_stride: int = 1  # every k-th training frame (cheaper cells); evaluation always uses every frame
    pool: str = "backbone"  # backbone (torchvision's 6 x 6 / 7 x 7) or a side for AlexNet's and VGG16's pooling

    @property
    def name(self) -> str:
        extra = (f"-drops{self.train_drops}" if self.train_drops else "") + (
            f"-stride{self.frame_stride}" if self.frame_stride > 1 else ""
        )
        return f"{self.backbone}-{self.modality}-{'+'.join(self.tasks)}-fold{self.fold}{extra}"


def ablation_grid(
    backbones: list[str],
    modalities: list[str],
    tasks: list[str],
    networks: str,
    folds: list[int],
    weights: str = "none",
    head: str = "paper",
    depth_input: str = "paper",
    selected: tuple[str, str] | None = None,
    stride_unselected: int = 1,
    stride_selected: int = 1,
    pool: str = "backbone",
) -> list[RunSpec]:
    """Every run of the study: ``networks`` is ``separate`` (one network per task, the paper) or ``joint``
    (one network, one head per task). The ``selected`` (backbone, modality) cell trains on every
    ``stride_selected``-th frame, the others on every ``stride_unselected``-th."""
    if networks not in ("separate", "joint"):
        raise ParamError(f"networks must be separate or joint, got {networks!r} (params.yaml ablation.networks)")
    if stride_unselected < 1 or stride_selected < 1:
        raise ParamError(
            f"frame_stride and frame_stride_unselected must be >= 1, got {stride_selected}, {stride_unselected} "
            "(params.yaml ablation)"
        )
    task_sets = [(t,) for t in tasks] if networks == "separate" else [tuple(tasks)]
    return [
        RunSpec(
            b,
            m,
            ts,
            f,
            weights,
            head,
            depth_input,
            0,
            stride_selected if selected in (None, (b, m)) else stride_unselected,
            pool,
        )
        for f in folds
        for b in backbones
        for m in modalities
        for ts in task_sets
    ]


def parse_folds(value) -> list[int]:
    if str(value).strip() == "all":
        return [1, 2, 3, 4]
    try:
        folds = [int(v) for v in str(value).split(",")]
    except ValueError:
        folds = []
    if not folds or any(f not in (1, 2, 3, 4) for f in folds):
        raise ParamError(
            f"folds {value!r}: use 1 (the paper's split), all, or a comma-separated list of 1..4 (params.yaml "
            "ablation.folds)"
        )
    return folds


def _loss(logits: dict[str, torch.Tensor], labels: dict[str, torch.Tensor]) -> torch.Tensor:
    return sum(nn.functional.cross_entropy(logits[t].float(), labels[t]) for t in logits)


@torch.no_grad()
def predict_frames(net: GarmentNet, x: torch.Tensor, precision: str, batch_size: int = 128) -> dict[str, np.ndarray]:
    """Softmax probabilities per task for frames ``x`` ``[N, C, S, S]``."""
    net.eval()
    device = device_of(net)
    out: dict[str, list[np.ndarray]] = {t: [] for t in net.tasks}
    for i in range(0, len(x), batch_size):
        with autocast(precision, device):
            logits = net(x[i : i + batch_size].to(device).contiguous(memory_format=torch.channels_last))
        for t, v in logits.items():
            out[t].append(torch.softmax(v.float(), 1).cpu().numpy())
    return {
        t: np.concatenate(v) if v else np.zeros((0, n))
        for (t, v), n in zip(out.items(), net.tasks.values(), strict=True)
    }


def _evaluate(net: GarmentNet, x, labels, precision: str) -> dict[str, float]:
    probs = predict_frames(net, x, precision)
    row = {}
    for t, p in probs.items():
        y = labels[t].numpy()
        row[f"{t}_loss"] = (
            float(-np.log(np.clip(p[np.arange(len(y)), y], 1e-12, None)).mean()) if len(y) else float("nan")
        )
        row[f"{t}_acc"] = float((p.argmax(1) == y).mean()) if len(y) else float("nan")
    return row


def train_classifier(
    net: GarmentNet,
    train: VideoSet,
    val: VideoSet,
    cfg: TrainConfig,
    checkpoint: str | os.PathLike | None = None,
    run_params: dict | None = None,
    progress: bool = True,
    stop_after_epoch: int | None = None,
) -> pd.DataFrame:
    """Train ``net`` on the frames of ``train`` with SGD (cross-entropy summed over its tasks).

    Returns the history (one row per epoch, train and validation loss/accuracy per task). With a
    ``checkpoint`` path, every epoch is saved and a rerun with the same params resumes after the
    last saved epoch. ``stop_after_epoch`` simulates an interruption (tests).
    """
    x, labels, _ = train.frames(net.tasks)
    vx, vlabels, _ = val.frames(net.tasks)
    labels = {t: labels[t] for t in net.tasks}
    vlabels = {t: vlabels[t] for t in net.tasks}
    x = x.contiguous(memory_format=torch.channels_last)
    device = device_of(net)
    params = [p for p in net.parameters() if p.requires_grad]
    optimiser = make_optimiser(params, cfg)
    run_params = {"train": asdict(cfg), **(run_params or {})}
    best = BestEpoch()  # the epoch with the best validation accuracy (mean over tasks)
    augment = Augment(cfg.augment_rotate_deg, cfg.augment_flip, cfg.augment_scale, cfg.augment_depth_noise)
    depth = net.modality == "depth"
    model = distributed(net)
    progress = progress if is_main_process() else False

    def run_epoch(epoch: int) -> dict:
        net.train()
        loss_sum, seen, correct = 0.0, 0, {t: 0 for t in net.tasks}
        batches = epoch_batches(len(x), cfg.batch_size, cfg.seed, epoch)
        for b, idx in enumerate(bar(batches, desc=f"epoch {epoch}", unit="batch", leave=False, progress=progress)):
            xb = x[idx].to(device, non_blocking=True)
            if augment.active:
                xb = augment_batch(xb, augment, batch_generator(cfg.seed, epoch, b), depth)
            with autocast(cfg.precision, device):
                logits = model(xb)
            yb = {t: labels[t][idx].to(device) for t in net.tasks}
            loss = _loss(logits, yb)
            optimiser.zero_grad(set_to_none=True)
            loss.backward()
            optimiser.step()
            loss_sum += loss.item() * len(idx)
            seen += len(idx)
            for t in net.tasks:
                correct[t] += int((logits[t].argmax(1) == yb[t]).sum())
        tally = all_reduce_sum([loss_sum, seen, *correct.values()])
        loss_sum, seen, correct = tally[0], tally[1], dict(zip(correct, tally[2:], strict=True))
        row = {
            "epoch": epoch,
            "train_loss": loss_sum / seen,
            **{f"train_{t}_acc": correct[t] / seen for t in net.tasks},
        }
        row.update({f"val_{k}": v for k, v in _evaluate(net, vx, vlabels, cfg.precision).items()})
        best.update(float(np.mean([row[f"val_{t}_acc"] for t in net.tasks])) if len(vx) else float(epoch), epoch, net)
        return row

    history = run_epochs(
        cfg.epochs,
        run_epoch,
        {"model": net, "optimiser": optimiser, "best": best},
        checkpoint,
        run_params,
        progress,
        desc=run_params.get("name", "train"),
        postfix=lambda row: {k: round(v, 3) for k, v in row.items() if k.startswith("val_") and k.endswith("acc")},
        stop_after_epoch=stop_after_epoch,
    )
    chosen = history[-1]["epoch"] if history else 0
    if cfg.select_epoch == "best" and best.model is not None:
        net.load_state_dict(best.model)
        chosen = best.epoch
    out = pd.DataFrame(history)
    if len(out):
        out["selected"] = out["epoch"] == chosen
    return out


def selected_row(history: pd.DataFrame) -> pd.Series:
    """The history row of the epoch whose weights the run kept (the last one for older histories)."""
    if "selected" in history and history["selected"].any():
        return history[history["selected"].astype(bool)].iloc[-1]
    return history.iloc[-1]


@dataclass
class RunResult:
    spec: RunSpec
    history: pd.DataFrame
    predictions: pd.DataFrame  # one row per test frame: video_id, frame index, task, actual, predicted, p_<class>
    confusion: dict[str, ConfusionCounts] = field(default_factory=dict)
    net: GarmentNet | None = None


def frame_predictions(net: GarmentNet, data: VideoSet, precision: str) -> pd.DataFrame:
    """Per-frame predictions of ``net`` on ``data`` (long format: one row per frame and task)."""
    x, labels, video_ids = data.frames(net.tasks)
    probs = predict_frames(net, x, precision)
    index = (
        np.concatenate([np.arange(len(data.inputs[v])) for v in data.videos["video_id"]])
        if len(x)
        else np.zeros(0, int)
    )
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
    return pd.concat(rows, ignore_index=True)


def confusion_from_predictions(pred: pd.DataFrame, task: str) -> ConfusionCounts:
    sub = pred[pred["task"] == task]
    return ConfusionCounts(TASK_CLASSES[task]).add(sub["actual"].tolist(), sub["predicted"].tolist())


def training_subset(data: VideoSet, train_drops: int = 0, frame_stride: int = 1) -> VideoSet:
    """``data`` with its training split cut down: the first ``train_drops`` training videos of each garment
    (in drop order; 0 keeps all) and every ``frame_stride``-th frame of each training and validation video
    (validation picks the best epoch; at 10 Hz neighbouring frames are alike). The test videos stay whole."""
    from cpdyn.frames import drop_number

    videos = data.videos
    if train_drops < 0 or frame_stride < 1:
        raise ParamError(f"train_drops must be >= 0 and frame_stride >= 1, got {train_drops}, {frame_stride}")
    if train_drops:
        train = videos[videos["split"] == "train"].assign(_drop=lambda v: v["video_id"].map(drop_number))
        keep = set(train.sort_values(["garment", "_drop"]).groupby("garment").head(train_drops)["video_id"])
        videos = videos[(videos["split"] != "train") | videos["video_id"].isin(keep)].reset_index(drop=True)
    inputs = {v: data.inputs[v] for v in videos["video_id"]}
    if frame_stride > 1:
        for v in videos.loc[videos["split"].isin(("train", "val")), "video_id"]:
            inputs[v] = inputs[v][::frame_stride]
    return VideoSet(videos, inputs)


def _code_fingerprint() -> str:
    """Of the code that can change what this module trains (``result_sources``): a cell's checkpoint is not
    resumed by other code, and a new param of another stage retrains nothing."""
    return code_fingerprint(*result_sources(__name__))


def data_fingerprint(videos_csv, segment_dir) -> str:
    """sha256 over the video table and every segmented video: checkpoints of other data are not reused."""
    h = hashlib.sha256(Path(videos_csv).read_bytes())
    for path in sorted(Path(segment_dir).glob("*.npz")):
        h.update(path.name.encode())
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


def run_config(
    spec: RunSpec,
    videos_csv,
    segment_dir,
    cfg: TrainConfig,
    val_frac: float,
    checkpoint_dir: str | os.PathLike | None,
    progress: bool = True,
    keep_model: bool = True,
    fingerprint: str | None = None,
    device: str = "auto",
) -> RunResult:
    """Train one grid cell on its fold and predict every frame of the unseen (test) garments.

    With a ``checkpoint_dir``, training is saved every epoch (``{name}.pt``) and a finished run
    leaves ``{name}.done.pt`` (history, predictions and, with ``keep_model``, the weights), so a
    rerun with the same params and data resumes where it stopped and skips finished cells.
    """
    run_params = {
        "name": spec.name,
        "spec": asdict(spec),
        "val_frac": val_frac,
        "train": asdict(cfg),
        "data": fingerprint or data_fingerprint(videos_csv, segment_dir),
        "code": _code_fingerprint(),
    }
    ckpt = Path(checkpoint_dir) / f"{spec.name}.pt" if checkpoint_dir else None
    done = Path(checkpoint_dir) / f"{spec.name}.done.pt" if checkpoint_dir else None
    tasks = {t: len(TASK_CLASSES[t]) for t in spec.tasks}
    state = resume(done, run_params)
    if state is not None and (state.get("model") is not None or not keep_model):
        net = None
        if state.get("model") is not None:
            net = GarmentNet(spec.backbone, spec.modality, tasks, spec.head, spec.depth_input, spec.pool)
            net.load_state_dict(state["model"])
        pred = pd.DataFrame(state["predictions"])
        return RunResult(
            spec,
            pd.DataFrame(state["history"]),
            pred,
            {t: confusion_from_predictions(pred, t) for t in spec.tasks},
            net,
        )
    data = load_videos(
        videos_csv, segment_dir, spec.modality, spec.fold, val_frac, cfg.seed, depth_input=spec.depth_input
    )
    data = training_subset(data, spec.train_drops, spec.frame_stride)
    net = build_model(
        spec.backbone,
        spec.modality,
        tasks,
        spec.weights,
        spec.head,
        seed=cfg.seed,
        depth_input=spec.depth_input,
        pool=spec.pool,
    )
    net = net.to(pick_device(device), memory_format=torch.channels_last)
    history = train_classifier(
        net, data.subset("train"), data.subset("val"), cfg, ckpt, run_params=run_params, progress=progress
    )
    pred = frame_predictions(net, data.subset("test"), cfg.precision)
    if done is not None:
        net = net.cpu()
        save_checkpoint(
            done,
            params=run_params,
            history=history.to_dict("records"),
            predictions=pred.to_dict("list"),
            model=net.state_dict() if keep_model else None,
        )
        if is_main_process():
            ckpt.unlink(missing_ok=True)
    return RunResult(
        spec, history, pred, {t: confusion_from_predictions(pred, t) for t in spec.tasks}, net if keep_model else None
    )


def paper_table(results: list[RunResult], task: str) -> pd.DataFrame:
    """Table 1 (shape) or 2 (weight): this run's per-class accuracy next to the paper's.

    With several folds a cell is ``mean ± std`` over folds; rows follow the paper's order."""
    rows = []
    cols = TABLE_COLUMNS[task] + ["Average"]
    for (backbone, modality), paper in PAPER_TABLES[task].items():
        runs = [
            r for r in results if r.spec.backbone == backbone and r.spec.modality == modality and task in r.spec.tasks
        ]
        if not runs:
            continue
        values = np.array([accuracy_row(r.confusion[task]) for r in runs])
        label = f"{BACKBONE_TITLES[backbone]} ({modality})"
        if len(runs) == 1:
            ours = [f"{v:.1f}" for v in values[0]]
        else:
            ours = [f"{m:.1f} ± {s:.1f}" for m, s in zip(np.nanmean(values, 0), np.nanstd(values, 0), strict=True)]
        rows.append({"Feature extractor": label, "Source": "cpdyn", **dict(zip(cols, ours, strict=True))})
        rows.append(
            {"Feature extractor": label, "Source": "paper", **dict(zip(cols, [f"{v:.1f}" for v in paper], strict=True))}
        )
    return pd.DataFrame(rows).set_index(["Feature extractor", "Source"]) if rows else pd.DataFrame()


def summary_metrics(results: list[RunResult]) -> dict:
    """Small, deterministic metrics: per grid cell and task, test accuracy and class-average accuracy
    (mean and std over folds)."""
    out: dict[str, dict] = {}
    cells: dict[tuple, list] = {}
    for r in results:
        for t in r.spec.tasks:
            cells.setdefault((r.spec.backbone, r.spec.modality, t), []).append(r)
    for (b, m, t), runs in cells.items():
        avg = [accuracy_row(r.confusion[t])[-1] / 100 for r in runs]
        acc = [r.confusion[t].accuracy() for r in runs]
        entry = {
            "class_avg_acc": round(float(np.mean(avg)), 4),
            "frame_acc": round(float(np.mean(acc)), 4),
            "val_acc": round(float(np.mean([selected_row(r.history)[f"val_{t}_acc"] for r in runs])), 4),
            "epoch": int(np.mean([selected_row(r.history)["epoch"] for r in runs])),
        }
        if len(runs) > 1:
            entry.update(class_avg_acc_std=round(float(np.std(avg)), 4), folds=len(runs))
        out.setdefault(f"{b}-{m}", {})[t] = entry
    return out


def save_model(
    path: str | os.PathLike, net: GarmentNet, spec: RunSpec, cfg: TrainConfig, metrics: dict, history: pd.DataFrame
) -> None:
    """The trained network with everything needed to rebuild it, its params and metrics."""
    save_checkpoint(
        path,
        model=net.state_dict(),
        spec=asdict(spec),
        train=asdict(cfg),
        tasks=net.tasks,
        metrics=metrics,
        history=history.to_dict("records"),
    )


def write_predictions(path, results: list[RunResult]) -> None:
    frames = []
    for r in results:
        p = r.predictions.copy()
        p.insert(0, "run", r.spec.name)
        p.insert(1, "fold", r.spec.fold)
        p.insert(2, "train_drops", r.spec.train_drops)  # 0: all (the grid); fewer: a learning-curve run
        frames.append(p)
    write_csv(path, pd.concat(frames, ignore_index=True))


def is_selected(spec: RunSpec, backbone: str, modality: str, fold: int) -> bool:
    return (spec.backbone, spec.modality, spec.fold) == (backbone, modality, fold)


def save_selected(
    out_dir, results: list[RunResult], backbone: str, modality: str, fold: int, cfg: TrainConfig, metrics: dict
) -> dict[str, str]:
    """Save the chosen extractor(s) for step 4: ``{out_dir}/{run}.pt`` and ``selected.json``
    mapping each task to its network file."""
    chosen = [r for r in results if is_selected(r.spec, backbone, modality, fold)]
    if not chosen:
        raise ParamError(
            f"the selected extractor {backbone}/{modality} (fold {fold}) is not in the grid: add it to "
            f"ablation.backbones/modalities or change ablation.select_backbone/select_modality (params.yaml)"
        )
    mapping = {}
    for r in chosen:
        path = Path(out_dir) / f"{r.spec.name}.pt"
        save_model(path, r.net, r.spec, cfg, metrics.get(f"{backbone}-{modality}", {}), r.history)
        mapping.update({t: path.name for t in r.spec.tasks})
    write_json(Path(out_dir) / "selected.json", mapping)
    return mapping


def write_curves(plots_dir, results: list[RunResult]) -> None:
    """One CSV per run and task (epoch, train/val loss and accuracy) for ``dvc plots``."""
    plots_dir = Path(plots_dir)
    for r in results:
        for t in r.spec.tasks:
            h = r.history
            curve = pd.DataFrame(
                {
                    "epoch": h["epoch"],
                    "train_loss": h["train_loss"],
                    "train_acc": h[f"train_{t}_acc"],
                    "val_loss": h[f"val_{t}_loss"],
                    "val_acc": h[f"val_{t}_acc"],
                }
            ).round(5)
            write_csv(plots_dir / f"{r.spec.backbone}-{r.spec.modality}-{t}-fold{r.spec.fold}.csv", curve)


def train_config(cfg: AblationConfig) -> TrainConfig:
    """The per-cell training hyper-parameters of the stage's config: its ``TrainConfig`` fields."""
    return pick(TrainConfig, cfg)


def parse_learning_curve(value) -> list[int]:
    """``"2,4"`` -> [2, 4]: training drops per garment of the learning curve's extra runs ("" for none)."""
    text = str(value).strip()
    if not text:
        return []
    try:
        drops = sorted({int(v) for v in text.split(",")})
    except ValueError:
        drops = [0]
    if any(d < 1 for d in drops):
        raise ParamError(
            f"learning_curve {value!r}: comma-separated numbers of training drops per garment, each >= 1, or '' "
            f"(params.yaml ablation.learning_curve)"
        )
    return drops


def plan(cfg: AblationConfig) -> tuple[TrainConfig, list[int], list[RunSpec]]:
    """The training config, the folds and the grid of the stage's config, each list checked with an
    error that names its params.yaml key."""
    from cpdyn.frames import parse_list, parse_tasks
    from cpdyn.models import BACKBONES, MODALITIES, parse_pool

    folds = parse_folds(cfg.folds)
    specs = ablation_grid(
        parse_list(cfg.backbones, BACKBONES, "ablation.backbones"),
        parse_list(cfg.modalities, MODALITIES, "ablation.modalities"),
        parse_tasks(cfg.tasks),
        cfg.networks,
        folds,
        cfg.weights,
        cfg.head,
        cfg.depth_input,
        (cfg.select_backbone, cfg.select_modality),
        cfg.frame_stride_unselected,
        cfg.frame_stride,
        parse_pool(cfg.pool),
    )
    parse_learning_curve(cfg.learning_curve)
    return train_config(cfg), folds, specs


def run_grid(
    cfg: AblationConfig, videos_csv, segment_dir, checkpoint_dir, progress=True, device: str = "auto"
) -> list[RunResult]:
    """Every cell of the grid (``run_config``), keeping the weights of the selected extractor only.
    Under torchrun every process trains every cell together (DDP), one cell after another."""
    from cpdyn.training import dist_info

    train, folds, specs = plan(cfg)
    fingerprint = data_fingerprint(videos_csv, segment_dir)
    results = []
    for spec in bar(specs, progress if is_main_process() else False, desc="ablation grid", unit="run"):
        keep = is_selected(spec, cfg.select_backbone, cfg.select_modality, folds[0])
        results.append(
            run_config(
                spec, videos_csv, segment_dir, train, cfg.val_frac, checkpoint_dir, progress, keep, fingerprint, device
            )
        )
        if dist_info()[1] > 1:
            torch.distributed.barrier()
    return results


def run_learning_curve(
    cfg: AblationConfig, videos_csv, segment_dir, checkpoint_dir, progress=True, device: str = "auto"
) -> list[RunResult]:
    """The selected cell of the first fold again with fewer training drops per garment (``learning_curve``)."""
    import dataclasses

    train, folds, specs = plan(cfg)
    chosen = [s for s in specs if is_selected(s, cfg.select_backbone, cfg.select_modality, folds[0])]
    fingerprint = data_fingerprint(videos_csv, segment_dir)
    runs = [dataclasses.replace(s, train_drops=n) for n in parse_learning_curve(cfg.learning_curve) for s in chosen]
    return [
        run_config(
            s, videos_csv, segment_dir, train, cfg.val_frac, checkpoint_dir, progress, False, fingerprint, device
        )
        for s in bar(runs, progress, desc="learning curve", unit="run")
    ]


def learning_curve_table(
    full: list[RunResult], curve: list[RunResult], train_videos: pd.DataFrame, backbone: str, modality: str
) -> pd.DataFrame:
    """Test (unseen garments) and validation accuracy per task against training drops per garment:
    the ``curve`` runs and the selected cell trained on every training drop (``full``)."""
    all_drops = int(train_videos[train_videos["split"] == "train"].groupby("garment")["video_id"].count().min())
    rows = []
    for r in [
        x
        for x in full
        if x.spec.backbone == backbone and x.spec.modality == modality and x.spec.fold == full[0].spec.fold
    ] + curve:
        drops = r.spec.train_drops or all_drops
        for t in r.spec.tasks:
            rows.append(
                {
                    "train_drops": min(drops, all_drops),
                    "task": t,
                    "test_acc": round(r.confusion[t].accuracy(), 4),
                    "val_acc": round(float(selected_row(r.history)[f"val_{t}_acc"]), 4),
                }
            )
    return (
        pd.DataFrame(rows)
        .drop_duplicates(["train_drops", "task"], keep="last")
        .sort_values(["task", "train_drops"])
        .reset_index(drop=True)
    )


def headline_metrics(grid: dict, selected: str, folds: list[int]) -> dict:
    """The few numbers ``dvc metrics show`` prints for this stage: the selected extractor's test
    (unseen garments) and validation accuracy per task. The whole grid goes to its own file."""
    out: dict = {"selected": selected, "folds": folds}
    for task, m in grid.get(selected, {}).items():
        out[f"{task}_test_acc"] = m["frame_acc"]
        out[f"{task}_test_class_avg_acc"] = m["class_avg_acc"]
        out[f"{task}_val_acc"] = m["val_acc"]
    return out


@dataclass
class StageOutputs:
    """What ``write_outputs`` wrote, for the notebook to display."""

    folds: list[int]
    grid: dict
    split: pd.DataFrame
    learning: pd.DataFrame


def write_outputs(
    cfg: AblationConfig,
    results: list[RunResult],
    curve: list[RunResult],
    videos_csv,
    out_dir,
    plots_dir,
    metrics_path,
    grid_path,
) -> StageOutputs:
    """Every file of the stage: the selected extractor (``selected.json`` and its weights), the split,
    the frame predictions, Tables 1 and 2, the learning curve, the training curves (``plots_dir``), the
    headline metrics (``metrics_path``) and the whole grid's (``grid_path``)."""
    from cpdyn.frames import video_split

    train, folds, _ = plan(cfg)
    selected = f"{cfg.select_backbone}-{cfg.select_modality}"
    grid = summary_metrics(results)
    out_dir = Path(out_dir)
    save_selected(out_dir, results, cfg.select_backbone, cfg.select_modality, folds[0], train, grid)
    write_curves(plots_dir, results)
    write_predictions(out_dir / "test_predictions.csv", results)
    split = video_split(videos_csv, folds[0], cfg.val_frac, cfg.seed)
    write_csv(out_dir / "split.csv", split[["video_id", "garment", "shape", "weight_class", "split"]])
    for t in ("shape", "weight"):
        table = paper_table(results, t)
        if not table.empty:
            write_csv(out_dir / f"table_{t}.csv", table.reset_index())
    learning = learning_curve_table(results, curve, split, cfg.select_backbone, cfg.select_modality)
    write_csv(out_dir / "learning_curve.csv", learning)
    curve_acc = {f"{t}_test_acc": dict(zip(g.train_drops.astype(str), g.test_acc)) for t, g in learning.groupby("task")}
    write_json(grid_path, {"selected": selected, "folds": folds, "grid": grid, "learning_curve": curve_acc})
    write_json(metrics_path, headline_metrics(grid, selected, folds))
    return StageOutputs(folds, grid, split, learning)


def selected_confusions(results: list[RunResult], cfg: AblationConfig, fold: int) -> dict[str, ConfusionCounts]:
    """The test confusion matrix of each task of the selected extractor on ``fold``, by title."""
    return {
        f"{BACKBONE_TITLES[r.spec.backbone]} ({r.spec.modality}) · {t} · fold {r.spec.fold}": r.confusion[t]
        for r in results
        if is_selected(r.spec, cfg.select_backbone, cfg.select_modality, fold)
        for t in r.spec.tasks
    }


def task_histories(results: list[RunResult], fold: int) -> dict[str, pd.DataFrame]:
    """Each grid cell's history on ``fold`` per task, with columns train_loss, val_loss, train_acc, val_acc."""
    return {
        f"{BACKBONE_TITLES[r.spec.backbone]} ({r.spec.modality}) · {t}": r.history.rename(
            columns={f"train_{t}_acc": "train_acc", f"val_{t}_acc": "val_acc", f"val_{t}_loss": "val_loss"}
        )
        for r in results
        if r.spec.fold == fold
        for t in r.spec.tasks
    }
