"""The schema of ``params.yaml``: one frozen dataclass per section, each field a key with its checks in
``param(...)`` (a type from the annotation, and ``choices``, ``minimum``, ``maximum``), checked once by
``check_value`` whether a config is read from the file (``cpdyn.config``) or built in code (``check_fields``).

A parameter is added in three places: ``params.yaml``, its dataclass here, and the code that reads it."""

from __future__ import annotations

import dataclasses
import difflib
from dataclasses import dataclass, field
from typing import Any

from cpdyn.errors import ParamError

_MISSING = dataclasses.MISSING


def param(default=_MISSING, *, choices=None, minimum=None, maximum=None, doc: str = "") -> Any:
    """A dataclass field with its checks (``choices``, ``minimum``, ``maximum``) in its metadata."""
    meta = {"choices": choices, "minimum": minimum, "maximum": maximum, "doc": doc}
    return field(default=default, metadata=meta)


PRECISIONS = ("fp32", "bf16")  # fp32: the reference, the same recipe on every machine; bf16: an explicit choice


PRECISION_CHOICES = PRECISIONS


# "auto" once probed the CPU (bf16 where AMX or AVX-512 BF16 was found): the same params then gave other
# numbers, and another verdict, on another CPU. It is refused with this hint.
REMOVED_VALUES = {
    "auto": "precision auto was removed (it picked bf16 or fp32 from the CPU's flags, so the numbers changed with "
    "the machine); set fp32 (the reference) or bf16"
}


SEED_MAX = 2**32 - 1  # numpy's and torch's seeds alike


HEAD_NAMES = ("paper", "relu-dropout")


MAX_HEAD_WIDTH = 65536


DEVICE_NAME = r"auto|cpu|mps|cuda(:\d+)?"


def head_widths(head: str) -> tuple[int, ...] | None:
    """The hidden widths of a Linear-only classifier head (``"1024,256"``), or None for a named head
    (``paper``, ``relu-dropout``); anything else is a ``ParamError``."""
    if str(head) in HEAD_NAMES:
        return None
    fix = f"use {' or '.join(HEAD_NAMES)} or hidden widths such as '1024,256' (params.yaml ablation.head)"
    try:
        widths = tuple(int(h) for h in str(head).split(",") if h.strip())
    except ValueError:
        raise ParamError(f"ablation.head {head!r}: {fix}") from None
    if not all(1 <= w <= MAX_HEAD_WIDTH for w in widths):
        raise ParamError(f"ablation.head {head!r}: every width must be in 1..{MAX_HEAD_WIDTH}; {fix}")
    return widths


def check_value(key: str, value, meta) -> str | None:
    """What ``value`` of the field ``key`` should be by its ``param(...)`` checks (``one of ...``, ``>= lo``,
    ``<= hi``), or None when it passes: the one check of choices and ranges, for a config read from params.yaml
    (``config.build``) and one built in code (``check_fields``) alike."""
    choices, lo, hi = meta.get("choices"), meta.get("minimum"), meta.get("maximum")
    if choices is not None and value not in choices:
        hint = REMOVED_VALUES.get(value) if key.endswith(".precision") else None
        return f"one of {', '.join(map(str, choices))}" + (f" ({hint})" if hint else "")
    if lo is not None and value < lo:
        return f">= {lo}"
    if hi is not None and value > hi:
        return f"<= {hi}"
    return None


def check_fields(obj, section: str) -> None:
    """Each field of the config ``obj`` within its ``param(...)`` checks (``check_value``): a config built in code
    is held to the same rules as one read from ``params.yaml``."""
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        expected = check_value(f"{section}.{f.name}", value, f.metadata)
        if expected is not None:
            raise ParamError(f"{section}.{f.name} must be {expected}, got {value!r}")


@dataclass(frozen=True)
class ImportConfig:
    """Step 1 (``import:``): which captures, how strictly, and the weight classes."""

    source: str
    on_error: str = param(choices=("fail", "skip"))
    min_frames: int = param(minimum=2)
    release_depth_bits: str = param(choices=("auto", "8", "16"))
    catalogue: str = param(doc="garment catalogue CSV for release data without split CSVs; empty: none")
    light_max_g: float = param(minimum=0)
    heavy_min_g: float = param(minimum=0)
    max_image_pixels: int = param(minimum=256)

    def __post_init__(self):
        check_fields(self, "import")
        if not self.light_max_g < self.heavy_min_g:
            raise ParamError(
                f"import.light_max_g ({self.light_max_g:g}) must be below import.heavy_min_g ({self.heavy_min_g:g}): "
                "light < light_max_g <= medium <= heavy_min_g < heavy"
            )


@dataclass(frozen=True)
class SegmentConfig:
    """Step 2 (``segment:``): HSV thresholds of the green background and sleeve, cleaning, crop, input side."""

    hue_min: int = param(35, minimum=0, maximum=179, doc="OpenCV hue, 0..179: green is about 35..90")
    hue_max: int = param(90, minimum=0, maximum=179)
    sat_min: int = param(120, minimum=0, maximum=255)
    val_min: int = param(40, minimum=0, maximum=255, doc="darker pixels stay garment (JPEG chroma bleeds)")
    open_px: int = param(3, minimum=1)
    close_px: int = param(5, minimum=1)
    min_component_frac: float = param(0.002, minimum=0, maximum=1)
    crop: str = param("frame", choices=("video", "frame", "none"))
    input_px: int = param(64, minimum=16, maximum=1024, doc="model input side in pixels")
    pad_frac: float = param(0.08, minimum=0, maximum=1, doc="margin around the garment's box, share of its side")
    iou_target: float = param(0.95, minimum=0, maximum=1, doc="mean mask IoU the report asks for")

    def __post_init__(self):
        check_fields(self, "segment")
        if self.hue_min > self.hue_max:
            raise ParamError(f"segment.hue_min ({self.hue_min}) must not exceed segment.hue_max ({self.hue_max})")


@dataclass(frozen=True)
class TrainConfig:
    """How one ablation cell trains: the training part of ``ablation:``, and exactly what a cell's
    checkpoint hashes (so that changing the grid does not retrain the other cells). No field has a
    default: ``params.yaml`` sets every one (its comments give the paper's values)."""

    epochs: int = param(minimum=1)
    batch_size: int = param(minimum=1)
    optimiser: str = param(choices=("sgd", "adam", "adamw"), doc="adam(w) trains from random weights")
    lr: float = param(minimum=0, doc="the peak rate under the onecycle schedule")
    momentum: float = param(minimum=0, maximum=1, doc="SGD only")
    weight_decay: float = param(minimum=0, doc="decoupled (adamw) or L2 (sgd, adam)")
    schedule: str = param(choices=("constant", "onecycle"), doc="onecycle: warm-up, then cosine decay")
    precision: str = param(choices=PRECISION_CHOICES)
    seed: int = param(minimum=0, maximum=SEED_MAX, doc="a whole number >= 0")
    augment_rotate_deg: float = param(minimum=0, maximum=180)
    augment_flip: bool = param()
    augment_scale: float = param(minimum=0, maximum=0.9)
    augment_depth_noise: float = param(minimum=0)
    select_epoch: str = param(choices=("best", "last"), doc="best: the best validation epoch's weights")

    def __post_init__(self):
        check_fields(self, "ablation")


@dataclass(frozen=True, kw_only=True)
class AblationConfig(TrainConfig):
    """Step 3 (``ablation:``): the grid of backbones x modalities x tasks on the first fold, the extractor
    it selects (trained on every fold), and how each cell trains (the fields of ``TrainConfig``). Lists are
    comma-separated strings, parsed and checked by ``cpdyn.ablation.grid.plan``."""

    backbones: str
    modalities: str
    tasks: str
    networks: str = param(choices=("joint", "separate"))
    folds: str
    weights: str
    head: str
    pool: str
    val_garments: int = param(minimum=0, doc="whole training garments of each shape held out for validation")
    select: str = param(doc="best: the best candidate on the validation garments; or backbone-modality")
    extractors: str = param(doc="all, or the backbones whose grid cells may become the extractor (comma-separated)")
    backbone_lr: str = param(doc="backbone:lr pairs (comma-separated): a backbone's own peak rate; the rest use lr")
    depth_input: str = param(choices=("garment", "paper"))
    frame_stride: int = param(minimum=1, doc="the extractor trains and validates on every k-th frame of each fold")
    grid_frame_stride: int = param(minimum=1, doc="every cell of the grid trains and validates on every k-th frame")
    grid_epochs: int = param(minimum=1, doc="every cell of the grid trains this many epochs (the extractor: epochs)")
    grid_test_stride: int = param(minimum=1, maximum=4, doc="the grid's cells are tested on every k-th frame (<= 4)")
    n_boot: int = param(minimum=100, doc="bootstrap resamples of the grid's garment-level intervals")
    learning_curve: str
    seeds: int = param(minimum=1, maximum=100, doc="training seeds of every grid cell: seed, seed + 1, ...")

    def __post_init__(self):
        super().__post_init__()
        head_widths(self.head)

    def seed_list(self) -> tuple[int, ...]:
        """The grid's training seeds: ``seed``, ``seed + 1``, ... (``seeds`` of them); the first one's extractor is
        handed to step 4."""
        return tuple(self.seed + i for i in range(self.seeds))


@dataclass(frozen=True)
class LstmConfig:
    """Step 4 (``lstm:``): the paper's LSTM (Adam, StepLR, the window, the CE weight) and the recipe of the other
    dynamics models (``sequence_*``). No field has a default: ``params.yaml`` sets every one."""

    epochs: int = param(minimum=1)
    batch_size: int = param(minimum=1)
    lr: float = param(minimum=0)
    step_size: int = param(minimum=1)
    gamma: float = param(minimum=0)
    window: int = param(minimum=1)
    ce_weight: float = param(minimum=0)
    scheme: str = param(choices=("cached", "per_window"))
    precision: str = param(choices=PRECISION_CHOICES)
    seed: int = param(minimum=0, maximum=SEED_MAX, doc="a whole number >= 0")
    seeds: int = param(minimum=1, maximum=100, doc="training seeds of every model: seed, seed + 1, ...")
    models: str = param(doc="comma-separated dynamics models: paper (the LSTM, always), sequence, motion, frame")
    sequence_hidden: int = param(minimum=1, maximum=4096, doc="hidden width of the sequence and motion models")
    sequence_epochs: int = param(minimum=1)
    sequence_lr: float = param(minimum=0)
    sequence_batch_size: int = param(minimum=1, doc="videos per step")

    def __post_init__(self):
        check_fields(self, "lstm")  # the names of lstm.models: model_registry.check_models (step 4's code)

    def model_list(self) -> tuple[str, ...]:
        return tuple(m.strip() for m in self.models.split(",") if m.strip())

    def seed_list(self) -> tuple[int, ...]:
        """The training seeds: ``seed``, ``seed + 1``, ... (``seeds`` of them), the first one's models the reference."""
        return tuple(self.seed + i for i in range(self.seeds))


@dataclass(frozen=True)
class ContinuousConfig:
    """Step 5 (``continuous:``): the moving average, the early-stop rule and the bootstrap."""

    window: int = param(minimum=1)
    margin: float = param(minimum=0, maximum=1)
    patience: int = param(minimum=1)
    n_boot: int = param(minimum=100, maximum=100_000, doc="bootstrap resamples (memory grows with it)")
    precision: str = param(choices=PRECISION_CHOICES)
    seed: int = param(minimum=0, maximum=SEED_MAX, doc="a whole number >= 0")

    def __post_init__(self):
        check_fields(self, "continuous")


@dataclass(frozen=True)
class ReportConfig:
    """The study report (``report:``): the targets the default study is held to, as shares."""

    target_val_shape: float = param(minimum=0, maximum=1, doc="shape on the seen garments' validation drops")
    target_shape: float = param(minimum=0, maximum=1, doc="continuous shape on the unseen garments")
    target_shape_lower: float = param(minimum=0, maximum=1, doc="... whose 95 % interval's lower bound exceeds")
    target_weight: float = param(minimum=0, maximum=1, doc="continuous weight on the unseen garments")


@dataclass(frozen=True)
class RunConfig:
    """How the training stages run (``run:``): where, and in how many processes. The results do not
    depend on it beyond floating-point rounding (a GPU), so checkpoints are reused across it."""

    device: str = param(doc="auto (a GPU if there is one), cpu, cuda, cuda:1 ...")
    nproc: int = param(minimum=1, maximum=256, doc="above 1: train under torchrun with this many processes")
    fold_processes: int = param(minimum=1, maximum=256, doc="processes that train step 4's folds at once on the CPU")

    def __post_init__(self):
        import re

        check_fields(self, "run")
        if not re.fullmatch(DEVICE_NAME, self.device):
            raise ParamError(f"run.device {self.device!r} is not a device: use auto, cpu, cuda, cuda:N or mps")


SECTIONS: dict[str, type] = {
    "import": ImportConfig,
    "segment": SegmentConfig,
    "ablation": AblationConfig,
    "lstm": LstmConfig,
    "continuous": ContinuousConfig,
    "report": ReportConfig,
    "run": RunConfig,
}


def pick(cls: type, cfg):
    """A dataclass ``cls`` whose fields are taken by name from ``cfg`` (a stage config that has them all)."""
    return cls(**{f.name: getattr(cfg, f.name) for f in dataclasses.fields(cls)})


# The parsers of the params that hold lists, pairs or named choices: each value is read here once, into plain
# Python values, with an error that names its params.yaml key (``ablation.grid.plan`` holds step 3's).


def parse_list(value, allowed: tuple[str, ...], name: str) -> list[str]:
    """``"alexnet,vgg16"`` (or a list) -> checked list; a clear error names the param."""
    items = [v.strip() for v in (value.split(",") if isinstance(value, str) else value) if str(v).strip()]
    bad = [v for v in items if v not in allowed]
    if bad or not items:
        near = difflib.get_close_matches(bad[0], allowed, n=1) if bad else []
        raise ParamError(
            f"params.yaml {name}: {', '.join(bad) or 'nothing'} not allowed"
            + (f" (did you mean {near[0]}?)" if near else "")
            + f"; choose from {', '.join(allowed)} (comma-separated)"
        )
    return items


def parse_select(value, backbones: list[str], modalities: list[str]) -> tuple[str, str] | None:
    """``best`` -> None (chosen on the validation garments), or ``backbone-modality`` -> that cell, which must
    be in the grid."""
    text = str(value).strip()
    if text == "best":
        return None
    backbone, _, modality = text.rpartition("-")
    if backbone not in backbones or modality not in modalities:
        cells = ", ".join(f"{b}-{m}" for b in backbones for m in modalities)
        raise ParamError(
            f"ablation.select {value!r}: use best (the grid's best cell on the validation garments) or one of the "
            f"grid's cells: {cells} (params.yaml)"
        )
    return backbone, modality


def parse_extractors(value: str, backbones: list[str], registered: tuple[str, ...]) -> list[str]:
    """``all`` -> every backbone of the grid (``backbones``); else the comma-separated backbones of
    ``ablation.extractors``, each one of the ``registered``."""
    if str(value).strip() == "all":
        return list(backbones)
    return parse_list(value, registered, "ablation.extractors")


def parse_backbone_lr(value: str, backbones: tuple[str, ...]) -> dict[str, float]:
    """``"alexnet:0.0003,vgg16:0.0003"`` -> {backbone: peak lr}: each backbone's own rate (the rest train at
    ``lr``), every name one of the registered ``backbones`` (one the grid may leave out) and every rate a
    number > 0."""
    out: dict[str, float] = {}
    for item in filter(None, (v.strip() for v in str(value).split(","))):
        name, _, rate = item.partition(":")
        try:
            lr = float(rate)
        except ValueError:
            lr = -1.0
        if name not in backbones or lr <= 0 or name in out:
            raise ParamError(
                f"ablation.backbone_lr {value!r}: give backbone:lr pairs, comma-separated, each backbone once and "
                f"one of {', '.join(backbones)}, each lr > 0, e.g. alexnet:0.0003 ('' for "
                "none: every backbone at ablation.lr) (params.yaml)"
            )
        out[name] = lr
    return out


def parse_folds(value, numbers: dict[str, set[int]] | None) -> list[int]:
    """``ablation.folds`` as fold numbers: ``all`` is every garment number that every shape of the data has
    (``numbers``: per shape, its garment numbers, ``splits.shape_garment_numbers``), a list is checked against
    them. A number that some shapes lack is never a fold: ``all`` leaves it out (``untested_garments`` names the
    garments that then always train), a list naming it is an error that says which shapes lack it. Without the
    data (``numbers`` None: the params check before any stage) only the form is checked."""
    text = str(value).strip()
    usage = "use all, or a comma-separated list of garment numbers (params.yaml ablation.folds)"
    if text == "all":
        folds = None
    else:
        try:
            folds = [int(v) for v in text.split(",")]
        except ValueError:
            folds = []
        if not folds or any(f < 1 for f in folds) or len(set(folds)) != len(folds):
            raise ParamError(f"folds {value!r}: {usage}")
    if numbers is None:
        return folds or []
    common = sorted(set.intersection(*map(set, numbers.values()))) if numbers else []
    if folds is None:
        if not common:
            raise ParamError(
                f"folds all: no garment number is shared by every shape ({_numbering(numbers)}): a fold holds "
                "garment k of every shape out, so number the garments of each shape from 1 (<shape>_<number>)"
            )
        return common
    for f in folds:
        lacking = sorted(shape for shape, own in numbers.items() if f not in own)
        if lacking:
            raise ParamError(
                f"folds {value!r}: fold {f} holds out garment {f} of every shape, but {', '.join(lacking)} "
                f"{'has' if len(lacking) == 1 else 'have'} no garment {f} ({_numbering(numbers)}): {usage}, "
                f"from the numbers every shape has ({', '.join(map(str, common)) or 'none'})"
            )
    return folds


def _numbering(numbers: dict[str, set[int]]) -> str:
    return "; ".join(f"{shape} {', '.join(map(str, sorted(own)))}" for shape, own in sorted(numbers.items()))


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


def parse_pool(pool) -> str:
    """``backbone`` (torchvision's pooling: AlexNet 6 x 6, VGG16 7 x 7) or a side such as ``3``."""
    text = str(pool).strip()
    if text == "backbone" or (text.isdigit() and 1 <= int(text) <= 15):
        return text
    raise ParamError(
        f"pool {pool!r}: use backbone (torchvision's 6x6 / 7x7) or a side from 1 to 15 (params.yaml ablation.pool)"
    )
