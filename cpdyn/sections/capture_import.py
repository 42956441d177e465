"""The ``import:`` section of ``params.yaml`` as its dataclass (``config.ImportConfig``), each field a key with its
checks (``param``). ``cpdyn.config`` imports it by name when the section is read, so that a new key here reruns only
the stages that read ``import:`` (their ``params:`` in ``dvc.yaml``) and the params check."""

from __future__ import annotations

from dataclasses import dataclass

from cpdyn.errors import ParamError
from cpdyn.params_schema import check_fields, param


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
