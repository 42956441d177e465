"""The ``report:`` section of ``params.yaml`` as its dataclass (``config.ReportConfig``), each field a key with its
checks (``param``). ``cpdyn.config`` imports it by name when the section is read, so that a new key here reruns only
the stages that read ``report:`` (their ``params:`` in ``dvc.yaml``) and the params check."""

from __future__ import annotations

from dataclasses import dataclass

from cpdyn.params_schema import param


@dataclass(frozen=True)
class ReportConfig:
    """The study report (``report:``): the targets the default study is held to, as shares."""

    target_val_shape: float = param(minimum=0, maximum=1, doc="shape on the seen garments' validation drops")
    target_shape: float = param(minimum=0, maximum=1, doc="continuous shape on the unseen garments")
    target_shape_lower: float = param(minimum=0, maximum=1, doc="... whose 95 % interval's lower bound exceeds")
    target_weight: float = param(minimum=0, maximum=1, doc="continuous weight on the unseen garments")
