"""The ``lstm:`` section of ``params.yaml`` as its dataclass (``config.LstmConfig``), each field a key with its checks
(``param``). ``cpdyn.config`` imports it by name when the section is read, so that a new key here reruns only the
stages that read ``lstm:`` (their ``params:`` in ``dvc.yaml``) and the params check."""

from __future__ import annotations

from dataclasses import dataclass

from cpdyn.params_schema import PRECISIONS, SEED_MAX, check_fields, param, split_names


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
    precision: str = param(choices=PRECISIONS)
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
        return split_names(self.models)

    def seed_list(self) -> tuple[int, ...]:
        """The training seeds: ``seed``, ``seed + 1``, ... (``seeds`` of them), the first one's models the reference."""
        return tuple(self.seed + i for i in range(self.seeds))
