"""Step 3's grid: every cell (backbone x modality x task set x fold) of the stage's config, and the
learning curve's extra runs, each list read from ``ablation:`` with an error that names its key."""

from __future__ import annotations

from dataclasses import dataclass

from cpdyn.config import AblationConfig, TrainConfig, pick
from cpdyn.errors import ParamError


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
    *,
    backbones: list[str],
    modalities: list[str],
    tasks: list[str],
    networks: str,
    folds: list[int],
    weights: str,
    head: str,
    depth_input: str,
    selected: tuple[str, str] | None,
    stride_unselected: int,
    stride_selected: int,
    pool: str,
) -> list[RunSpec]:
    """Every run of the study: ``networks`` is ``separate`` (one network per task, the paper) or ``joint``
    (one network, one head per task). The ``selected`` (backbone, modality) cell trains on every fold of
    ``folds`` and on every ``stride_selected``-th frame; the grid's other cells on the first fold only (as
    the paper's Tables 1 and 2) and every ``stride_unselected``-th frame. Without a ``selected`` cell every
    cell trains on every fold. The first fold's cells come first."""
    task_sets = [(t,) for t in tasks] if networks == "separate" else [tuple(tasks)]
    return [
        RunSpec(
            backbone=b,
            modality=m,
            tasks=ts,
            fold=f,
            weights=weights,
            head=head,
            depth_input=depth_input,
            frame_stride=stride_selected if selected in (None, (b, m)) else stride_unselected,
            pool=pool,
        )
        for f in folds
        for b in backbones
        for m in modalities
        for ts in task_sets
        if f == folds[0] or selected in (None, (b, m))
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
        backbones=parse_list(cfg.backbones, BACKBONES, "ablation.backbones"),
        modalities=parse_list(cfg.modalities, MODALITIES, "ablation.modalities"),
        tasks=parse_tasks(cfg.tasks),
        networks=cfg.networks,
        folds=folds,
        weights=cfg.weights,
        head=cfg.head,
        depth_input=cfg.depth_input,
        selected=(cfg.select_backbone, cfg.select_modality),
        stride_unselected=cfg.frame_stride_unselected,
        stride_selected=cfg.frame_stride,
        pool=parse_pool(cfg.pool),
    )
    parse_learning_curve(cfg.learning_curve)
    return train_config(cfg), folds, specs


def is_selected(spec: RunSpec, backbone: str, modality: str, fold: int | None = None) -> bool:
    """Whether ``spec`` is the selected extractor's cell (on ``fold``, or on any fold)."""
    return (spec.backbone, spec.modality) == (backbone, modality) and fold in (None, spec.fold)
