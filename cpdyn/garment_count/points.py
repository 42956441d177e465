"""The points of the garment-count curve: for one run (k training garments of each shape, a seed), the default
recipe trained on the run's garments, as the default pipeline trains a fold (the extractor on its terms and with the
best-epoch rule, then the GRU on its frozen per-frame features), and both tested on the study's fixed test
garments. What a run is and which garments it trains on is ``curve``'s; this module trains and tests one."""

from __future__ import annotations

import dataclasses
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from cpdyn import continuous as cp
from cpdyn.ablation.grid import ablation_grid, cell_train_config, train_config
from cpdyn.ablation.train import (
    cell_network,
    data_fingerprint,
    frame_predictions,
    train_classifier,
    training_subset,
)
from cpdyn.atomic import write_csv
from cpdyn.checkpoints import code_files, result_sources, resume, save_checkpoint
from cpdyn.config import AblationConfig, LstmConfig, TrainConfig
from cpdyn.dynamics.feature_cache import cache_features, freeze
from cpdyn.dynamics.motion import frame_features, frame_probabilities, train_motion_model
from cpdyn.dynamics.registry import get_model, recipe_of
from cpdyn.dynamics.train import motion_inputs, trainer_arguments
from cpdyn.errors import ParamError
from cpdyn.frames import TASK_CLASSES, load_videos
from cpdyn.garment_count.curve import CurveRun, StudySplit
from cpdyn.labels import TASK_COLUMN
from cpdyn.models import MODALITIES, backbone_names
from cpdyn.params_schema import parse_backbone_lr, parse_list, parse_pool, parse_select
from cpdyn.run_spec import RunSpec
from cpdyn.splits import garment_number

STUDY_FOLD = 0  # a run's extractor is trained on the study's own split, no fold of the default pipeline's


@dataclass(frozen=True)
class Recipe:
    """The default pipeline's recipe as the study trains it: the extractor's cells (one per task set of
    ``ablation.networks``) with their training terms, and the dynamics model with its trainer's arguments."""

    cells: tuple[RunSpec, ...]  # the first seed's; a run replaces it
    train: TrainConfig
    dynamics: str
    dynamics_args: dict
    precision: str


def default_recipe(extractor: str, dynamics: str, ablation: AblationConfig, lstm: LstmConfig) -> Recipe:
    """``extractor`` (a cell, ``backbone-modality``) trained on the extractor's terms of ``ablation:`` (every
    ``frame_stride``-th frame, ``epochs``, the backbone's own rate, the best epoch kept), and the dynamics model
    ``dynamics`` (a registry entry beside the paper's LSTM) on ``lstm:``'s terms."""
    cell = parse_select(extractor, backbone_names(), MODALITIES)
    if cell is None:
        raise ParamError(f"curve.extractor {extractor!r}: name one cell, backbone-modality (e.g. compact-depth)")
    entry = get_model(dynamics)
    if entry.reference:
        raise ParamError(
            f"curve.dynamics {dynamics!r}: a per-frame model of the registry (e.g. sequence), not the paper's LSTM"
        )
    cells = ablation_grid(
        backbones=[cell[0]],
        modalities=[cell[1]],
        tasks=parse_list(ablation.tasks, tuple(TASK_CLASSES), "ablation.tasks"),
        networks=ablation.networks,
        fold=STUDY_FOLD,
        weights=ablation.weights,
        head=ablation.head,
        depth_input=ablation.depth_input,
        frame_stride=ablation.frame_stride,
        test_stride=1,
        pool=parse_pool(ablation.pool),
        seeds=(ablation.seed,),
    )
    train = cell_train_config(
        train_config(ablation), cell[0], parse_backbone_lr(ablation.backbone_lr, backbone_names())
    )
    args = trainer_arguments(entry.name, recipe_of(lstm, entry.name), train_motion_model, given=("seed",))
    return Recipe(tuple(cells), train, entry.name, args, lstm.precision)


def run_split(videos: pd.DataFrame, split: StudySplit, run: CurveRun) -> pd.DataFrame:
    """video_id and split of every video for ``run``: ``test`` and ``val`` for the study's fixed garments,
    ``train`` for the run's own, ``unused`` for the pool's other garments (read by no step)."""

    def which(shape: str, number: int) -> str:
        role = split.role(shape, number)
        return role if role != "pool" else "train" if number in run.train[shape] else "unused"

    names = [which(s, garment_number(g)) for s, g in zip(videos["shape"], videos["garment"], strict=True)]
    return pd.DataFrame({"video_id": videos["video_id"], "split": names})


def run_name(run: CurveRun) -> str:
    return f"k{run.k}-seed{run.seed}"


def train_point(
    run: CurveRun,
    split_table: pd.DataFrame,
    recipe: Recipe,
    *,
    videos_csv,
    segment_dir,
    run_dir: str | os.PathLike,
    progress: bool = True,
) -> tuple[pd.DataFrame, dict]:
    """Train and test one run: its split saved as ``split.csv`` in ``run_dir``, the extractor trained on the run's
    training garments (validated on the fixed validation garments), the dynamics model on its frozen features,
    both tested on every frame of the fixed test garments. Returns (one row per test video and task: ``frame_acc``,
    the share of the video's frames the extractor gets right, and ``continuous``, 1 where the dynamics model's
    moving-average decision over the video is right; the run's record: validation accuracies, kept epochs,
    seconds). A finished run is read back from ``point.done.pt`` (the same params, data and code)."""
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    split_csv = run_dir / "split.csv"
    write_csv(split_csv, split_table)
    params = {
        "run": dataclasses.asdict(run),
        "split": split_table.values.tolist(),
        "cells": [dataclasses.asdict(c) for c in recipe.cells],
        "train": dataclasses.asdict(recipe.train),
        "dynamics": recipe.dynamics,
        "dynamics_args": recipe.dynamics_args,
        "precision": recipe.precision,
        "data": data_fingerprint(videos_csv, segment_dir),
        "code": code_files(*result_sources(__name__)),
    }
    done = run_dir / "point.done.pt"
    state = resume(done, params)
    if state is not None:
        return pd.DataFrame(state["outcomes"]), state["record"]
    start = time.perf_counter()
    rows, record = [], {"k": run.k, "seed": run.seed}
    for cell in recipe.cells:
        data = load_videos(videos_csv, segment_dir, cell.modality, depth_input=cell.depth_input, split_csv=split_csv)
        cell_rows, cell_record = _train_cell(
            dataclasses.replace(cell, seed=run.seed), data, recipe, run_dir, params, progress
        )
        rows, record = rows + cell_rows, record | cell_record
    record["seconds"] = round(time.perf_counter() - start, 1)
    outcomes = pd.DataFrame(rows)
    save_checkpoint(done, params=params, outcomes=outcomes.to_dict("list"), record=record)
    for cell in recipe.cells:
        _extractor_checkpoint(run_dir, cell).unlink(missing_ok=True)
        for task in cell.tasks:
            _dynamics_checkpoint(run_dir, recipe, task).unlink(missing_ok=True)
    return outcomes, record


def _extractor_checkpoint(run_dir: Path, spec: RunSpec) -> Path:
    return run_dir / f"extractor-{'+'.join(spec.tasks)}.pt"  # one network per task set (ablation.networks)


def _dynamics_checkpoint(run_dir: Path, recipe: Recipe, task: str) -> Path:
    return run_dir / f"{recipe.dynamics}_{task}.pt"


def _train_cell(spec: RunSpec, data, recipe: Recipe, run_dir: Path, params: dict, progress: bool):
    """One extractor cell of a run (``spec``, the run's seed) on every ``frame_stride``-th frame of ``data``'s
    training and validation videos, then the dynamics model of each of its tasks on its frozen features, both
    tested on ``data``'s test videos: (``_test_rows`` of its tasks, the kept epochs and validation accuracies)."""
    frames = training_subset(data, 0, spec.frame_stride, 1)  # the extractor's terms: every k-th frame
    cfg = dataclasses.replace(recipe.train, seed=spec.seed)
    net = cell_network(spec, "cpu")
    history = train_classifier(
        net,
        frames.subset("train"),
        frames.subset("val"),
        cfg,
        checkpoint=_extractor_checkpoint(run_dir, spec),
        run_params={
            "name": f"{run_dir.name} extractor {'+'.join(spec.tasks)}",
            **params,
            "cell": dataclasses.asdict(spec),
        },
        progress=progress,
    )
    kept = history[history["selected"]].iloc[-1]
    test = data.subset("test")
    single = frame_predictions(net, test, cfg.precision)
    freeze(net)
    caches = {s: cache_features(net, data.subset(s), recipe.precision, False) for s in ("train", "val", "test")}
    rows, record = [], {}
    for task in spec.tasks:
        inputs = motion_inputs(data, caches, task)
        model, dyn_history, epoch = train_motion_model(
            recipe.dynamics,
            task,
            inputs["train"],
            inputs["val"],
            seed=spec.seed,
            **recipe.dynamics_args,
            checkpoint=_dynamics_checkpoint(run_dir, recipe, task),
            run_params=params,
            progress=progress,
        )
        rows += _test_rows(task, test.videos, single, model, caches["test"])
        record |= {
            f"{task}_val_acc": float(kept[f"val_{task}_acc"]),
            f"{task}_epoch": int(kept["epoch"]),
            f"{task}_{recipe.dynamics}_val_acc": float(
                dyn_history.loc[dyn_history["epoch"] == epoch, "val_acc"].iloc[0]
            ),
            f"{task}_{recipe.dynamics}_epoch": int(epoch),
        }
    return rows, record


@torch.no_grad()
def _test_rows(task: str, videos: pd.DataFrame, single: pd.DataFrame, model, cache: dict) -> list[dict]:
    """One row per test video of ``task``: the single frames' share right and the dynamics model's decision."""
    classes = TASK_CLASSES[task]
    frame_ok = (
        single[single["task"] == task]
        .assign(ok=lambda d: d["actual"] == d["predicted"])
        .groupby("video_id")["ok"]
        .mean()
    )
    rows = []
    for v in videos.itertuples():
        probs = frame_probabilities(model, frame_features(cache[v.video_id]))
        actual = getattr(v, TASK_COLUMN[task])
        rows.append(
            {
                "video_id": v.video_id,
                "garment": v.garment,
                "shape": v.shape,
                "task": task,
                "actual": actual,
                "frame_acc": float(frame_ok[v.video_id]),
                "continuous": float(classes[cp.sequence_decision(probs)] == actual),
            }
        )
    return rows


def outcome_matrix(outcomes: pd.DataFrame, measure: str) -> tuple[np.ndarray, np.ndarray]:
    """Of one task's outcome rows of every run (``run`` column), ``measure`` as [runs, test videos] in the runs'
    order and the videos' order, and each video's garment (the clusters every interval resamples)."""
    table = outcomes.pivot(index="run", columns="video_id", values=measure)
    table = table.loc[list(dict.fromkeys(outcomes["run"]))]
    garments = outcomes.drop_duplicates("video_id").set_index("video_id")["garment"]
    return table.to_numpy(float), garments[table.columns].to_numpy()
