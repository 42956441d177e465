"""The paper's training recipes as complete configs for the unit tests: the dataclasses of ``cpdyn.config``
have no defaults (params.yaml sets every value), so a test names the recipe it trains with and what it
changes."""

from __future__ import annotations

from cpdyn.config import LstmConfig, TrainConfig
from cpdyn.weights import build_model

# the paper's extractor recipe: SGD lr 1e-3, momentum 0.9, 35 epochs, batch 100, no augmentation, last epoch
PAPER_TRAIN = {
    "epochs": 35,
    "batch_size": 100,
    "optimiser": "sgd",
    "lr": 1e-3,
    "momentum": 0.9,
    "weight_decay": 0.0,
    "schedule": "constant",
    "precision": "fp32",
    "seed": 42,
    "augment_rotate_deg": 0.0,
    "augment_flip": False,
    "augment_scale": 0.0,
    "augment_depth_noise": 0.0,
    "select_epoch": "last",
}
# the paper's LSTM: Adam lr 1e-4, StepLR(15, 0.1), 35 epochs, window 3, CE weight 1000; one seed, no other model
PAPER_LSTM = {
    "epochs": 35,
    "batch_size": 32,
    "lr": 1e-4,
    "step_size": 15,
    "gamma": 0.1,
    "window": 3,
    "ce_weight": 1000.0,
    "scheme": "cached",
    "precision": "fp32",
    "seed": 42,
    "seeds": 1,
    "models": "paper",
    "sequence_hidden": 64,
    "sequence_epochs": 30,
    "sequence_lr": 1e-3,
    "sequence_batch_size": 8,
}


def train_config(**changes) -> TrainConfig:
    """The paper's extractor recipe with ``changes``."""
    return TrainConfig(**{**PAPER_TRAIN, **changes})


def lstm_config(**changes) -> LstmConfig:
    """The paper's LSTM recipe with ``changes``."""
    return LstmConfig(**{**PAPER_LSTM, **changes})


# the paper's network: random init, Linear 9216-512-n head, the backbone's own pooling, depth / full scale
PAPER_NET = {"weights": "none", "head": "paper", "seed": 0, "depth_input": "paper", "pool": "backbone"}


def paper_net(backbone: str, modality: str, tasks: dict[str, int], **changes):
    """``build_model`` with the paper's network settings and ``changes``."""
    return build_model(backbone, modality, tasks, **{**PAPER_NET, **changes})


# the paper's cell: random weights aside (none can be downloaded here), its head, depth scaling, every frame, pooling
PAPER_CELL = {
    "weights": "none",
    "head": "paper",
    "depth_input": "paper",
    "frame_stride": 1,
    "pool": "backbone",
    "seed": 42,
}


def run_spec(backbone: str, modality: str, tasks: tuple[str, ...], **changes):
    """A cell of step 3 (``RunSpec``) on the paper's terms (``PAPER_CELL``) with ``changes``."""
    from cpdyn.run_spec import RunSpec

    return RunSpec(backbone, modality, tasks, **{**PAPER_CELL, **changes})
