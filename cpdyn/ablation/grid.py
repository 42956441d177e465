"""Step 3's grid: every cell (backbone x modality x task set) of the stage's config on the first fold, the
extractor chosen from it on the validation garments and its runs on the other folds, and the learning
curve's extra runs, each list read from ``ablation:`` with an error that names its key."""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import pandas as pd

from cpdyn.config import AblationConfig, TrainConfig, pick
from cpdyn.errors import ParamError
from cpdyn.params_schema import (
    parse_backbone_lr,
    parse_extractors,
    parse_folds,
    parse_learning_curve,
    parse_list,
    parse_pool,
    parse_select,
)
from cpdyn.run_spec import RunSpec


def ablation_grid(
    *,
    backbones: list[str],
    modalities: list[str],
    tasks: list[str],
    networks: str,
    fold: int,
    weights: str,
    head: str,
    depth_input: str,
    frame_stride: int,
    test_stride: int,
    pool: str,
    seeds: tuple[int, ...],
) -> list[RunSpec]:
    """Every cell of the grid on ``fold`` (the first fold, as the paper's Tables 1 and 2), all on the same
    frames (every ``frame_stride``-th of each training and validation drop, every ``test_stride``-th of each
    test drop) and epochs, each trained once with every one of ``seeds`` (a cell's seeds one after another):
    ``networks`` is ``separate`` (one network per task, the paper) or ``joint`` (one network, one head per
    task)."""
    task_sets = [(t,) for t in tasks] if networks == "separate" else [tuple(tasks)]
    return [
        RunSpec(
            backbone=b,
            modality=m,
            tasks=ts,
            fold=fold,
            weights=weights,
            head=head,
            depth_input=depth_input,
            frame_stride=frame_stride,
            pool=pool,
            test_stride=test_stride,
            seed=seed,
        )
        for b in backbones
        for m in modalities
        for ts in task_sets
        for seed in seeds
    ]


def fold_runs(grid: list[RunSpec], cells: list[tuple[str, str]], folds: list[int], frame_stride: int) -> list[RunSpec]:
    """The extractor's terms: each of ``cells`` (backbone, modality) of the grid trained on every
    ``frame_stride``-th frame of each fold of ``folds``, tested on every frame of its unseen garments: on the
    grid's fold with every seed of the grid (the extractor's seed spread), on the others with the first seed
    (the extractor handed to steps 4 and 5)."""
    first = grid[0].seed if grid else None
    return [
        dataclasses.replace(s, fold=f, frame_stride=frame_stride, test_stride=1)
        for f in folds
        for s in grid
        if _cell(s) in cells and (s.seed == first or f == grid[0].fold)
    ]


def first_seed(specs: list[RunSpec]) -> list[RunSpec]:
    """The runs of ``specs`` with the first training seed (``ablation.seed``): the extractor steps 4 and 5 read."""
    seeds = sorted({s.seed for s in specs})
    return [s for s in specs if s.seed == seeds[0]] if seeds else []


def _cell(spec: RunSpec) -> tuple[str, str]:
    return spec.backbone, spec.modality


def selected_row(history: pd.DataFrame) -> pd.Series:
    """The history row of the epoch whose weights the run kept (the last one for older histories)."""
    if "selected" in history and history["selected"].any():
        return history[history["selected"].astype(bool)].iloc[-1]
    return history.iloc[-1]


def validation_score(history, tasks) -> float:
    """The score that selects the extractor: minus the validation cross-entropy of the epoch a run kept,
    averaged over ``tasks`` (higher is better). A proper score of every validation frame's probabilities: on
    a few held-out garments an accuracy moves in coarse steps and rewards a network that is confidently
    wrong on a garment it has not seen (an RGB network that learned each training garment's colour)."""
    row = selected_row(history)
    return -float(np.mean([row[f"val_{t}_loss"] for t in tasks]))


def validation_accuracy(history, tasks) -> float:
    """The validation accuracy, averaged over ``tasks``, of the epoch a run kept (reported beside the score)."""
    row = selected_row(history)
    return float(np.mean([row[f"val_{t}_acc"] for t in tasks]))


def cell_train_config(train: TrainConfig, backbone: str, backbone_lr: dict[str, float]) -> TrainConfig:
    """The recipe ``backbone`` trains with: ``train`` at its own peak rate where ``backbone_lr`` has one."""
    return dataclasses.replace(train, lr=backbone_lr[backbone]) if backbone in backbone_lr else train


def candidate_cells(
    select: str, extractors: list[str], backbones: list[str], modalities: list[str]
) -> list[tuple[str, str]]:
    """The (backbone, modality) cells of the grid that may become the extractor: ``select``'s cell, or with
    ``best`` every modality of each backbone of ``extractors`` (which must be in the grid)."""
    fixed = parse_select(select, backbones, modalities)
    if fixed is not None:
        return [fixed]
    outside = [b for b in extractors if b not in backbones]
    if outside or not extractors:
        raise ParamError(
            f"ablation.extractors {','.join(extractors)!r}: name backbones of ablation.backbones "
            f"({', '.join(backbones)}), comma-separated (params.yaml)"
        )
    return [(b, m) for b in extractors for m in modalities]


def choose_extractor(results: list) -> tuple[str, str]:
    """The extractor handed to step 4: of the candidate cells' runs in the grid (the first fold, every cell on
    the grid's terms), the cell whose kept epoch scores best on the validation garments (``validation_score``,
    mean over a cell's networks and training seeds; the first such cell on a tie). Never the test garments."""
    scores: dict[tuple[str, str], list[float]] = {}
    for r in results:
        scores.setdefault(_cell(r.spec), []).append(validation_score(r.history, r.spec.tasks))
    return max(scores, key=lambda cell: float(np.mean(scores[cell])))


def untested_garments(numbers: dict[str, set[int]], folds: list[int]) -> list[str]:
    """The garments no fold tests (their number is not a fold): they train (or validate) in every fold."""
    return sorted(f"{shape}_{n}" for shape, own in numbers.items() for n in own if n not in folds)


def train_config(cfg: AblationConfig) -> TrainConfig:
    """The per-cell training hyper-parameters of the stage's config: its ``TrainConfig`` fields."""
    return pick(TrainConfig, cfg)


@dataclasses.dataclass(frozen=True)
class GridPlan:
    """Step 3's params with every list parsed and checked once (``plan``): what the stage trains."""

    train: TrainConfig  # the per-cell recipe (``TrainConfig``'s fields of ``ablation:``)
    folds: list[int]  # the data's folds (``parse_folds``), the first one the grid's
    grid: list[RunSpec]  # every cell of the grid on the first fold, every seed
    cells: list[tuple[str, str]]  # the (backbone, modality) cells that may become the extractor
    backbone_lr: dict[str, float]  # a backbone's own peak rate (the rest at ``train.lr``)
    learning_curve: list[int]  # the learning curve's training drops per garment


def plan(cfg: AblationConfig, numbers: dict[str, set[int]] | None) -> GridPlan:
    """Step 3's ``GridPlan`` of the stage's config, each list checked with an error that names its params.yaml
    key. The folds are the data's (``parse_folds``: ``numbers``, per shape its garment numbers); without the
    data (None: the params check) the grid is planned on fold 1 to check its lists."""
    from cpdyn.frames import TASK_CLASSES
    from cpdyn.models import MODALITIES, backbone_names

    folds = parse_folds(cfg.folds, numbers) or [1]
    backbones = parse_list(cfg.backbones, backbone_names(), "ablation.backbones")
    modalities = parse_list(cfg.modalities, MODALITIES, "ablation.modalities")
    specs = ablation_grid(
        backbones=backbones,
        modalities=modalities,
        tasks=parse_list(cfg.tasks, tuple(TASK_CLASSES), "ablation.tasks"),
        networks=cfg.networks,
        fold=folds[0],
        weights=cfg.weights,
        head=cfg.head,
        depth_input=cfg.depth_input,
        frame_stride=cfg.grid_frame_stride,
        test_stride=cfg.grid_test_stride,
        pool=parse_pool(cfg.pool),
        seeds=cfg.seed_list(),
    )
    extractors = parse_extractors(cfg.extractors, backbones, backbone_names())
    return GridPlan(
        train=train_config(cfg),
        folds=folds,
        grid=specs,
        cells=candidate_cells(cfg.select, extractors, backbones, modalities),
        backbone_lr=parse_backbone_lr(cfg.backbone_lr, backbone_names()),
        learning_curve=parse_learning_curve(cfg.learning_curve),
    )


def is_selected(spec: RunSpec, backbone: str, modality: str, fold: int | None = None) -> bool:
    """Whether ``spec`` is the selected extractor's cell (on ``fold``, or on any fold)."""
    return (spec.backbone, spec.modality) == (backbone, modality) and fold in (None, spec.fold)
