"""The ``segment:`` section of ``params.yaml`` as its dataclass (``config.SegmentConfig``), each field a key with its
checks (``param``). ``cpdyn.config`` imports it by name when the section is read, so that a new key here reruns only
the stages that read ``segment:`` (their ``params:`` in ``dvc.yaml``) and the params check."""

from __future__ import annotations

from dataclasses import dataclass

from cpdyn.errors import ParamError
from cpdyn.params_schema import check_fields, param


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
