"""Step 3's outputs: Tables 1 and 2 beside the paper's, the grid's metrics, the selected extractor handed
to step 4, the learning curve and the training curves, written by ``write_outputs``."""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from cpdyn import stage_files as files
from cpdyn.ablation.grid import (
    GridPlan,
    RunSpec,
    cell_train_config,
    is_selected,
    selected_row,
    untested_garments,
    validation_accuracy,
    validation_score,
)
from cpdyn.ablation.train import RunResult
from cpdyn.atomic import write_csv, write_json
from cpdyn.checkpoints import save_checkpoint
from cpdyn.config import AblationConfig, TrainConfig
from cpdyn.errors import ParamError
from cpdyn.frames import TASK_CLASSES, video_split
from cpdyn.labels import SHAPE_ABBREV, TASK_COLUMN, classes_present
from cpdyn.metrics import (
    ConfusionCounts,
    SeedGarmentDraws,
    accuracy_row,
    class_average,
    garment_confusions,
    percentile_interval,
    seed_garment_replicates,
)
from cpdyn.models import GarmentNet, get_backbone
from cpdyn.splits import shape_garment_numbers
from cpdyn.spread import over_runs


def backbone_title(backbone: str) -> str:
    """How the tables and the reports name ``backbone``: its registry entry's title."""
    return get_backbone(backbone).title


TABLE_COLUMNS = {"shape": [SHAPE_ABBREV[s] for s in TASK_CLASSES["shape"]], "weight": ["Light", "Medium", "Heavy"]}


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


@dataclass
class GridCell:
    """One cell of the grid for one task over its training seeds: per seed the class-average test accuracy
    (a share), the confusion counts per unseen garment (``[S, G, K, K]``, garments in one order for every
    cell) and the seed ensemble's (the seeds' probabilities averaged per frame)."""

    backbone: str
    modality: str
    task: str
    runs: list  # RunResult per seed, in seed order
    counts: np.ndarray  # [S, G, K, K]
    ensemble: np.ndarray  # [G, K, K]

    @property
    def name(self) -> str:
        return f"{self.backbone}-{self.modality}"

    @property
    def by_seed(self) -> np.ndarray:
        return class_average(self.counts.sum(1))


def _class_indices(pred: pd.DataFrame, task: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(actual, predicted, probabilities ``[N, K]``, video ids) of ``task``'s rows, sorted by video and frame."""
    classes = TASK_CLASSES[task]
    index = {c: i for i, c in enumerate(classes)}
    p = pred[pred["task"] == task].sort_values(["video_id", "frame_index"], kind="stable")
    probs = p[[f"p_{c}" for c in classes]].to_numpy(dtype=np.float64)
    return p["actual"].map(index).to_numpy(), p["predicted"].map(index).to_numpy(), probs, p["video_id"].to_numpy()


def grid_cells(results: list[RunResult], garment_of: dict[str, str]) -> dict[tuple[str, str, str], GridCell]:
    """The grid's runs gathered by (backbone, modality, task) over their training seeds (``GridCell``);
    ``garment_of``: video id -> garment."""
    gathered: dict[tuple[str, str, str], list[RunResult]] = {}
    for r in sorted(results, key=lambda r: r.spec.seed):
        for t in r.spec.tasks:
            gathered.setdefault((r.spec.backbone, r.spec.modality, t), []).append(r)
    garments = sorted({garment_of[v] for r in results for v in r.predictions["video_id"].unique()})
    out = {}
    for (b, m, t), runs in gathered.items():
        n = len(TASK_CLASSES[t])
        counts, probs = [], []
        for r in runs:
            actual, predicted, p, videos = _class_indices(r.predictions, t)
            clusters = [garment_of[v] for v in videos]
            counts.append(garment_confusions(actual, predicted, clusters, garments, n))
            probs.append(p)
        ensemble = garment_confusions(actual, np.mean(probs, 0).argmax(1), clusters, garments, n)
        out[b, m, t] = GridCell(b, m, t, runs, np.stack(counts), ensemble)
    return out


def cell_metrics(cell: GridCell, draws: SeedGarmentDraws, ensemble_draws: np.ndarray) -> dict:
    """A cell's entry of ``reports/ablation_grid.json`` (shares): the seed mean of the class-average test accuracy
    with its seeds' sample standard deviation and each seed's value, the 95 % interval over garments and seeds
    (``seed_garment_replicates``), the seed ensemble's class average with its garment-level interval, and the
    seed means of the frame accuracy, the validation accuracy and cross-entropy of the kept epochs."""
    by_seed = cell.by_seed
    ensemble = class_average(cell.ensemble[ensemble_draws].sum(1))
    rows = [selected_row(r.history) for r in cell.runs]
    t = cell.task
    return {
        "class_avg_acc": round(float(by_seed.mean()), 4),
        "class_avg_acc_sd": round(float(by_seed.std(ddof=1)), 4) if len(by_seed) > 1 else 0.0,
        "class_avg_acc_by_seed": [round(float(v), 4) for v in by_seed],
        "class_avg_ci95": [round(v, 4) for v in percentile_interval(seed_garment_replicates(cell.counts, draws))],
        "ensemble_class_avg_acc": round(float(class_average(cell.ensemble.sum(0))), 4),
        "ensemble_ci95": [round(v, 4) for v in percentile_interval(ensemble)],
        "frame_acc": round(float(np.mean([r.confusion[t].accuracy() for r in cell.runs])), 4),
        "val_acc": round(float(np.mean([row[f"val_{t}_acc"] for row in rows])), 4),
        "val_cross_entropy": round(float(np.mean([row[f"val_{t}_loss"] for row in rows])), 4),
        "val_cross_entropy_by_seed": [round(float(row[f"val_{t}_loss"]), 4) for row in rows],
        "epoch": [int(row["epoch"]) for row in rows],
        "train_tflop": round(sum(r.train_flops for r in cell.runs) / 1e12, 3),
        "seeds": [int(r.spec.seed) for r in cell.runs],
    }


def paired_difference(a: GridCell, b: GridCell, draws: SeedGarmentDraws) -> dict:
    """``a`` against ``b`` on the same garments and matched seeds (seed i of one with seed i of the other): the
    difference of their seed means and its 95 % interval over garments and seeds; ``verdict`` names the better
    cell where the interval excludes zero and is ``"tie"`` (this run cannot tell them apart) otherwise."""
    diff = seed_garment_replicates(a.counts, draws) - seed_garment_replicates(b.counts, draws)
    lo, hi = percentile_interval(diff)
    point = float(a.by_seed.mean() - b.by_seed.mean())
    verdict = a.name if lo > 0 else b.name if hi < 0 else "tie"
    return {"a": a.name, "b": b.name, "diff": round(point, 4), "ci95": [round(lo, 4), round(hi, 4)], "verdict": verdict}


def grid_comparisons(cells: dict[tuple[str, str, str], GridCell], draws: SeedGarmentDraws) -> dict[str, dict]:
    """What step 3 decides of the grid, per task: the cell with the best seed mean (``leader``) against every
    other cell, and each backbone's depth cell against its RGB cell (the paper's modality question), each a
    ``paired_difference``."""
    out = {}
    for task in TASK_CLASSES:
        of_task = [c for (_, _, t), c in cells.items() if t == task]
        if not of_task:
            continue
        leader = max(of_task, key=lambda c: float(c.by_seed.mean()))
        by_name = {(c.backbone, c.modality): c for c in of_task}
        modality = [
            paired_difference(by_name[b, "depth"], by_name[b, "rgb"], draws)
            for b in dict.fromkeys(c.backbone for c in of_task)
            if (b, "depth") in by_name and (b, "rgb") in by_name
        ]
        out[task] = {
            "leader": leader.name,
            "leader_vs_others": [paired_difference(leader, c, draws) for c in of_task if c is not leader],
            "depth_vs_rgb": modality,
        }
    return out


def paper_table(results: list[RunResult], task: str, grid: dict, classes: list[str]) -> pd.DataFrame:
    """Table 1 (shape) or 2 (weight): this run's per-class accuracy next to the paper's, each cpdyn cell as
    ``mean ± sd`` over its training seeds, with its class average's 95 % interval over garments and seeds, the
    seed ensemble's class average, the validation cross-entropy of the kept epochs (seed mean: the score that
    picks the extractor), its training TFLOP and seconds (all seeds) (``grid``: ``cell_metrics`` by cell and
    task). A class column is there for each of ``classes`` (those the data has): an absent class has no recall.

    Rows follow the paper's order, cpdyn's own backbones (no paper row) after them."""
    rows = []
    cols = TABLE_COLUMNS[task] + ["Average"]
    cells = list(PAPER_TABLES[task]) + [
        c for c in dict.fromkeys((r.spec.backbone, r.spec.modality) for r in results) if c not in PAPER_TABLES[task]
    ]  # the paper's cells in its order, then cpdyn's own (the compact CNN), which the paper has no row for
    for backbone, modality in cells:
        runs = [
            r for r in results if r.spec.backbone == backbone and r.spec.modality == modality and task in r.spec.tasks
        ]
        if not runs:
            continue
        values = np.array([accuracy_row(r.confusion[task]) for r in runs])
        label = f"{backbone_title(backbone)} ({modality})"
        ours = [over_runs(values[:, k]) for k in range(values.shape[1])]
        m = grid[f"{backbone}-{modality}"][task]
        lo, hi = m["class_avg_ci95"]
        costs = {
            "95 % CI": f"[{100 * lo:.0f}, {100 * hi:.0f}]",
            "ensemble": f"{100 * m['ensemble_class_avg_acc']:.1f}",
            "seeds": str(len(runs)),
            "val CE": f"{m['val_cross_entropy']:.3f}",
            "TFLOP": f"{sum(r.train_flops for r in runs) / 1e12:.2f}",
            "s": f"{sum(r.seconds for r in runs):.0f}",
        }
        rows.append({"Feature extractor": label, "Source": "cpdyn", **dict(zip(cols, ours, strict=True)), **costs})
        paper = PAPER_TABLES[task].get((backbone, modality))
        if paper is not None:
            rows.append(
                {
                    "Feature extractor": label,
                    "Source": "paper",
                    **dict(zip(cols, [f"{v:.1f}" for v in paper], strict=True)),
                    **dict.fromkeys(costs, ""),
                }
            )
    if not rows:
        return pd.DataFrame()
    absent = [col for col, c in zip(TABLE_COLUMNS[task], TASK_CLASSES[task], strict=True) if c not in classes]
    return pd.DataFrame(rows).drop(columns=absent).set_index(["Feature extractor", "Source"])


def grid_metrics(results: list[RunResult], garment_of: dict[str, str], n_boot: int, seed: int) -> tuple[dict, dict]:
    """The grid's entry of ``reports/ablation_grid.json``: per cell and task ``cell_metrics`` over its training
    seeds, and per task what step 3 decides of it (``grid_comparisons``), every interval from one set of
    resamples of the garments and seeds (``n_boot``, ``seed``), so that the comparisons are paired."""
    cells = grid_cells(results, garment_of)
    if not cells:
        return {}, {}
    shape = next(iter(cells.values())).counts.shape
    draws = SeedGarmentDraws.draw(shape[0], shape[1], n_boot, seed=seed)
    out: dict[str, dict] = {}
    for (b, m, t), cell in cells.items():
        out.setdefault(f"{b}-{m}", {})[t] = cell_metrics(cell, draws, draws.garments)
    return out, grid_comparisons(cells, draws)


def candidate_scores(candidates: list[RunResult]) -> dict[str, dict]:
    """Each candidate cell's validation cross-entropy and accuracy of the kept epochs (means over tasks and
    training seeds: what ``grid.choose_extractor`` compares), with the cross-entropy of each seed."""
    cells: dict[str, list[RunResult]] = {}
    for r in sorted(candidates, key=lambda r: r.spec.seed):
        cells.setdefault(f"{r.spec.backbone}-{r.spec.modality}", []).append(r)
    return {
        name: {
            "val_cross_entropy": round(float(np.mean([-validation_score(r.history, r.spec.tasks) for r in runs])), 4),
            "val_acc": round(float(np.mean([validation_accuracy(r.history, r.spec.tasks) for r in runs])), 4),
            "val_cross_entropy_by_seed": [round(-validation_score(r.history, r.spec.tasks), 4) for r in runs],
        }
        for name, runs in cells.items()
    }


def extractor_seed_spread(extractor: list[RunResult], fold: int) -> dict:
    """The selected extractor's class-average single-frame test accuracy on ``fold``'s unseen garments, one
    value per training seed (shares), with their mean and sample standard deviation, by task: how far another
    training run of the extractor moves the single-frame figures (steps 4 and 5 read the first seed's)."""
    runs = sorted((r for r in extractor if r.spec.fold == fold and not r.spec.train_drops), key=lambda r: r.spec.seed)
    out = {}
    for t in runs[0].spec.tasks if runs else ():
        values = np.array([accuracy_row(r.confusion[t])[-1] / 100 for r in runs])
        out[t] = {
            "fold": fold,
            "seeds": [int(r.spec.seed) for r in runs],
            "class_avg_acc_by_seed": [round(float(v), 4) for v in values],
            "class_avg_acc": round(float(values.mean()), 4),
            "class_avg_acc_sd": round(float(values.std(ddof=1)), 4) if len(values) > 1 else 0.0,
        }
    return out


def summary_metrics(results: list[RunResult]) -> dict:
    """Small, deterministic metrics of the extractor's runs (one per fold): per cell and task, test accuracy
    and class-average accuracy (mean and std over folds), and the validation accuracy of the kept epoch."""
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


def write_predictions(path, grid: list[RunResult], extractor: list[RunResult]) -> None:
    """Every test frame's probabilities of the grid's cells (on the grid's sample of frames) and of the
    extractor's runs (every frame of each fold), one row per frame and task, ``role`` telling which."""
    frames = []
    for role, results in (("grid", grid), ("extractor", extractor)):
        for r in results:
            p = r.predictions.copy()
            p.insert(0, "run", r.spec.name)
            p.insert(1, "fold", r.spec.fold)
            p.insert(2, "train_drops", r.spec.train_drops)  # 0: all (the grid); fewer: a learning-curve run
            p.insert(3, "role", role)
            frames.append(p)
    write_csv(path, pd.concat(frames, ignore_index=True))


def save_selected(
    out_dir, results: list[RunResult], backbone: str, modality: str, fold: int, cfg: TrainConfig, metrics: dict
) -> dict[str, str]:
    """Save the chosen extractor(s) for step 4: ``{out_dir}/{run}.pt`` and ``selected.json``
    mapping each task to its network file."""
    chosen = [r for r in results if is_selected(r.spec, backbone, modality, fold)]
    if not chosen:
        raise ParamError(
            f"the selected extractor {backbone}/{modality} (fold {fold}) is not in the grid: add it to "
            f"ablation.backbones/modalities or change ablation.select (params.yaml)"
        )
    mapping = {}
    for r in chosen:
        path = Path(out_dir) / f"{r.spec.name}.pt"
        save_model(path, r.net, r.spec, cfg, metrics.get(f"{backbone}-{modality}", {}), r.history)
        mapping.update({t: path.name for t in r.spec.tasks})
    write_json(Path(out_dir) / files.SELECTED, mapping)
    return mapping


def write_curves(plots_dir, results: list[RunResult], prefix: str = "") -> None:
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
            name = f"{prefix}{r.spec.backbone}-{r.spec.modality}-{t}-fold{r.spec.fold}-seed{r.spec.seed}.csv"
            write_csv(plots_dir / name, curve)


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


def headline_metrics(
    extractor: dict, selected: str, folds: list[int], by_fold: pd.DataFrame | None = None, spread: dict | None = None
) -> dict:
    """The few numbers ``dvc metrics show`` prints for this stage: the extractor's test (unseen garments) and
    validation (held-out training garments) accuracy per task, as means over its folds (``extractor``:
    ``summary_metrics`` of its runs), its test accuracy on each fold (``by_fold``: ``extractor_by_fold``) and the
    standard deviation of its class average over training seeds on the first fold (``spread``:
    ``extractor_seed_spread``). The whole grid goes to its own file."""
    out: dict = {"selected": selected, "folds": folds}
    rows = [] if by_fold is None else by_fold[["task", "fold", "frame_acc"]].itertuples(index=False)
    frame_acc = {(t, int(f)): float(a) for t, f, a in rows}
    for task, m in extractor.get(selected, {}).items():
        out[f"{task}_test_acc"] = m["frame_acc"]
        out[f"{task}_test_class_avg_acc"] = m["class_avg_acc"]
        out[f"{task}_val_acc"] = m["val_acc"]
        if spread and task in spread and len(spread[task]["seeds"]) > 1:
            out[f"{task}_test_class_avg_seed_sd"] = spread[task]["class_avg_acc_sd"]
        if frame_acc and len(folds) > 1:
            out[f"{task}_test_acc_by_fold"] = {
                str(f): round(frame_acc[task, f], 4) for f in folds if (task, f) in frame_acc
            }
    return out


def extractor_by_fold(results: list[RunResult], backbone: str, modality: str) -> pd.DataFrame:
    """The selected extractor's single-frame test accuracy on the unseen garments of every fold it was trained on
    (all test frames of the fold; a share) and its class average (%), both unrounded: one row per task and fold,
    in the order of the folds."""
    rows = [
        {
            "task": t,
            "fold": r.spec.fold,
            "frame_acc": r.confusion[t].accuracy(),
            "class_avg_acc": accuracy_row(r.confusion[t])[-1],
        }
        for r in sorted(results, key=lambda r: r.spec.fold)
        if is_selected(r.spec, backbone, modality) and not r.spec.train_drops
        for t in r.spec.tasks
    ]
    return pd.DataFrame(rows, columns=["task", "fold", "frame_acc", "class_avg_acc"])


@dataclass
class StageOutputs:
    """What ``write_outputs`` wrote, for the notebook to display."""

    folds: list[int]
    selected: tuple[str, str]  # the (backbone, modality) handed to step 4
    grid: dict
    split: pd.DataFrame
    learning: pd.DataFrame
    results: list[RunResult]  # every cell of the grid (the first fold, the grid's sample of frames)
    curve: list[RunResult]  # the learning curve's runs
    extractor: list[RunResult]  # the extractor handed to step 4, one run per fold
    choice: dict  # how it was chosen: the candidates' validation scores, the grid's and the extractor's terms
    tables: dict[str, pd.DataFrame]  # Tables 1 (shape) and 2 (weight): paper_table, as written
    data: dict  # what the data set gives the folds and the classes (data_record)


def write_outputs(
    cfg: AblationConfig,
    grid_plan: GridPlan,
    grid_runs: list[RunResult],
    extractor: list[RunResult],
    curve: list[RunResult],
    *,
    selected: tuple[str, str],
    candidates: list[RunResult],
    videos_csv,
    out_dir,
    plots_dir,
    metrics_path,
    grid_path,
) -> StageOutputs:
    """Every file of the stage: the extractor of each fold (``selected.json`` and its weights) with the fold's
    split, the frame predictions, Tables 1 and 2 (the grid), the learning curve, the training curves
    (``plots_dir``), the headline metrics (``metrics_path``: the extractor's) and the whole grid's
    (``grid_path``)."""
    train, folds = grid_plan.train, grid_plan.folds
    name = "-".join(selected)
    first_split = video_split(videos_csv, folds[0], cfg.val_garments)
    garment_of = dict(zip(first_split.video_id, first_split.garment))
    grid, decided = grid_metrics(grid_runs, garment_of, cfg.n_boot, cfg.seed)
    spread = extractor_seed_spread(extractor, folds[0])
    every_seed, extractor = extractor, [r for r in extractor if r.spec.seed == cfg.seed]  # steps 4-5 read seed 1
    extractor_metrics = summary_metrics(extractor)
    out_dir = Path(out_dir)
    recipe = cell_train_config(train, selected[0], grid_plan.backbone_lr)  # the recipe the extractor trained with
    for fold in folds:
        fold_dir = files.fold_dir(out_dir, fold)
        save_selected(fold_dir, extractor, *selected, fold, recipe, extractor_metrics)
        split = first_split if fold == folds[0] else video_split(videos_csv, fold, cfg.val_garments)
        write_csv(fold_dir / files.SPLIT, split[["video_id", "garment", "shape", "weight_class", "split"]])
    data = data_record(first_split, folds)
    write_json(out_dir / files.FOLDS, {"folds": folds, "untested_garments": data["untested_garments"]})
    write_curves(plots_dir, grid_runs)
    write_curves(plots_dir, extractor, prefix="extractor-")
    write_predictions(out_dir / files.TEST_PREDICTIONS, grid_runs, every_seed)
    by_fold = extractor_by_fold(extractor, *selected)
    write_csv(out_dir / files.EXTRACTOR_BY_FOLD, by_fold)
    tables = {t: paper_table(grid_runs, t, grid, data["classes_present"][t]) for t in ("shape", "weight")}
    for t, table in tables.items():
        if not table.empty:
            write_csv(files.paper_table(out_dir, t), table.reset_index())
    learning = learning_curve_table(extractor, curve, first_split, *selected)
    write_csv(out_dir / files.LEARNING_CURVE, learning)
    curve_acc = {f"{t}_test_acc": dict(zip(g.train_drops.astype(str), g.test_acc)) for t, g in learning.groupby("task")}
    choice = choice_record(cfg, folds[0], candidates)
    write_json(
        grid_path,
        {
            "selected": name,
            "choice": choice,
            "folds": folds,
            "data": data,
            "seeds": list(cfg.seed_list()),
            "grid": grid,
            "decided": decided,
            "extractor": extractor_metrics.get(name, {}),
            "extractor_seeds": spread,
            "learning_curve": curve_acc,
        },
    )
    write_json(metrics_path, headline_metrics(extractor_metrics, name, folds, by_fold, spread))
    return StageOutputs(folds, selected, grid, first_split, learning, grid_runs, curve, extractor, choice, tables, data)


def choice_record(cfg: AblationConfig, fold: int, candidates: list[RunResult]) -> dict:
    """How the extractor was chosen (``ablation_grid.json``'s ``choice``): the rule, the candidates' validation
    scores on ``fold``, the grid's terms and the extractor's."""
    return {
        "select": cfg.select,
        "on": (
            f"the validation garments of fold {fold}: cross-entropy of the kept epoch, mean over tasks and "
            "training seeds"
        ),
        "candidates": candidate_scores(candidates),
        "grid": {
            "frame_stride": cfg.grid_frame_stride,
            "epochs": cfg.grid_epochs,
            "test_stride": cfg.grid_test_stride,
            "backbone_lr": cfg.backbone_lr,
            "lr": cfg.lr,
        },
        "extractor": {"frame_stride": cfg.frame_stride, "epochs": cfg.epochs},
    }


def data_record(videos: pd.DataFrame, folds: list[int]) -> dict:
    """What the data set gives the folds and the classes: garments per shape, the garments no fold tests (a number
    some shape lacks), and per task the classes present and absent (chance and every class average are over the
    classes present)."""
    numbers = shape_garment_numbers(videos)
    present = classes_present({task: videos[column] for task, column in TASK_COLUMN.items()})
    return {
        "garments": {shape: len(own) for shape, own in sorted(numbers.items())},
        "untested_garments": untested_garments(numbers, folds),
        "classes_present": present,
        "classes_absent": {t: [c for c in TASK_CLASSES[t] if c not in present[t]] for t in TASK_CLASSES},
    }


def selected_confusions(results: list[RunResult], selected: tuple[str, str], fold: int) -> dict[str, ConfusionCounts]:
    """The test confusion matrix of each task of the selected extractor on ``fold``, by title."""
    return {
        f"{backbone_title(r.spec.backbone)} ({r.spec.modality}) · {t} · fold {r.spec.fold}": r.confusion[t]
        for r in results
        if is_selected(r.spec, *selected, fold)
        for t in r.spec.tasks
    }


def task_histories(results: list[RunResult], fold: int) -> dict[str, pd.DataFrame]:
    """Each grid cell's history on ``fold`` per task (its first training seed), with columns train_loss, val_loss,
    train_acc, val_acc."""
    return {
        f"{backbone_title(r.spec.backbone)} ({r.spec.modality}) · {t}": r.history.rename(
            columns={f"train_{t}_acc": "train_acc", f"val_{t}_acc": "val_acc", f"val_{t}_loss": "val_loss"}
        )
        for r in results
        if r.spec.fold == fold and r.spec.seed == min(x.spec.seed for x in results)
        for t in r.spec.tasks
    }
