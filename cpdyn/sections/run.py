"""The ``run:`` section of ``params.yaml`` as its dataclass (``config.RunConfig``), each field a key with its checks
(``param``). ``cpdyn.config`` imports it by name when the section is read, so that a new key here reruns only the
stages that read ``run:`` (their ``params:`` in ``dvc.yaml``) and the params check."""

from __future__ import annotations

from dataclasses import dataclass

from cpdyn.errors import ParamError
from cpdyn.params_schema import DEVICE_NAME, check_fields, param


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
