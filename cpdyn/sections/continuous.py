"""The ``continuous:`` section of ``params.yaml`` as its dataclass (``config.ContinuousConfig``), each field a key with
its checks (``param``). ``cpdyn.config`` imports it by name when the section is read, so that a new key here reruns
only the stages that read ``continuous:`` (their ``params:`` in ``dvc.yaml``) and the params check."""

from __future__ import annotations

from dataclasses import dataclass

from cpdyn.params_schema import PRECISIONS, SEED_MAX, check_fields, param


@dataclass(frozen=True)
class ContinuousConfig:
    """Step 5 (``continuous:``): the moving average, the early-stop rule and the bootstrap."""

    window: int = param(minimum=1)
    margin: float = param(minimum=0, maximum=1)
    patience: int = param(minimum=1)
    n_boot: int = param(minimum=100, maximum=100_000, doc="bootstrap resamples (memory grows with it)")
    precision: str = param(choices=PRECISIONS)
    seed: int = param(minimum=0, maximum=SEED_MAX, doc="a whole number >= 0")

    def __post_init__(self):
        check_fields(self, "continuous")
