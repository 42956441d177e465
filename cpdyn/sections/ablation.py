"""The ``ablation:`` section of ``params.yaml`` as its dataclass (``config.AblationConfig`` and
``config.TrainConfig``), each field a key with its checks (``param``). ``cpdyn.config`` imports it by name when the
section is read, so that a new key here reruns only the stages that read ``ablation:`` (their ``params:`` in
``dvc.yaml``) and the params check."""

from __future__ import annotations

from dataclasses import dataclass

from cpdyn.params_schema import PRECISIONS, SEED_MAX, check_fields, head_widths, param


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
    precision: str = param(choices=PRECISIONS)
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
