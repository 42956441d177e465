"""The study's own section of its params file (``garment_count:`` of ``studies/garment_count/params.yaml``): the
garments it draws and simulates, the fixed test and validation garments, the points of the curve and the trend.
The stages it shares with the default pipeline read their own sections of the same file (the weight classes'
thresholds are ``import:``'s, as in the default pipeline)."""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass

import yaml

from cpdyn.errors import ParamError
from cpdyn.params_schema import check_fields, param

SECTION = "garment_count"


@dataclass(frozen=True)
class GarmentCountConfig:
    """What the garment-count study draws, simulates and fits."""

    per_shape: int = param(minimum=3, doc="garments of each shape in the catalogue")
    catalogue_seed: int = param(minimum=0, doc="draws the garments' sizes, fabrics, weights and colours")
    drops: int = param(minimum=1, doc="simulated drops of each garment")
    frames: int = param(minimum=1, doc="frames of a drop")
    fps: float = param(minimum=1, doc="frames per second")
    width: int = param(minimum=16, doc="image width (the Xtion's QQVGA is 160)")
    height: int = param(minimum=16, doc="image height")
    synth_seed: int = param(minimum=0, doc="the simulation's seed")
    test_per_shape: int = param(minimum=1, doc="test garments of each shape, never trained on")
    val_per_shape: int = param(minimum=1, doc="validation garments of each shape")
    split_seed: int = param(minimum=0, doc="draws the test and validation garments")
    ks: str = param(doc="training garments of each shape at each point of the curve, comma-separated")
    seeds: str = param(doc="the training seeds of each point, comma-separated: one garment subset each")
    subset_seed: int = param(minimum=0, doc="draws each run's training garments")
    target: float = param(minimum=0, maximum=1, doc="the accuracy the trend is asked about")
    k_max: float = param(minimum=1, doc="garments a shape beyond which the trend is not extrapolated")
    n_boot: int = param(minimum=100, doc="bootstrap resamples of the trend")

    def __post_init__(self):
        check_fields(self, SECTION)
        if self.test_per_shape + self.val_per_shape >= self.per_shape:
            raise ParamError(
                f"{SECTION}: test_per_shape + val_per_shape ({self.test_per_shape} + {self.val_per_shape}) leave no "
                f"training garment of the {self.per_shape} of each shape: raise per_shape or hold out fewer"
            )
        for name in ("ks", "seeds"):
            values = self.numbers(name)
            if not values or len(set(values)) != len(values) or min(values) < (1 if name == "ks" else 0):
                raise ParamError(f"{SECTION}.{name} {getattr(self, name)!r}: distinct whole numbers, comma-separated")
        if max(self.numbers("ks")) > self.per_shape - self.test_per_shape - self.val_per_shape:
            raise ParamError(
                f"{SECTION}.ks {self.ks!r}: at most {self.per_shape - self.test_per_shape - self.val_per_shape} "
                "training garments of each shape are left after the test and validation garments"
            )

    def numbers(self, name: str) -> list[int]:
        """``ks`` or ``seeds`` as numbers (an ill-formed list is an empty one)."""
        try:
            return [int(v) for v in str(getattr(self, name)).split(",") if v.strip()]
        except ValueError:
            return []


def load(params_path: str | os.PathLike) -> GarmentCountConfig:
    """``garment_count:`` of ``params_path``: every key present, none unknown, each checked."""
    try:
        values = (yaml.safe_load(open(params_path)) or {}).get(SECTION)
    except (OSError, yaml.YAMLError) as err:
        raise ParamError(f"{params_path} cannot be read ({err})") from None
    if not isinstance(values, dict):
        raise ParamError(f"{params_path}: no section {SECTION}: (a mapping of its keys)")
    names = [f.name for f in dataclasses.fields(GarmentCountConfig)]
    unknown, missing = sorted(set(values) - set(names)), [n for n in names if n not in values]
    if unknown or missing:
        raise ParamError(
            f"{params_path}: section {SECTION}: "
            + (f"unknown key(s) {', '.join(unknown)}" if unknown else f"lacks {', '.join(missing)}")
            + " (cpdyn/garment_count/params.py says what each key means)"
        )
    try:
        return GarmentCountConfig(**values)
    except (ParamError, TypeError) as err:
        raise ParamError(f"{params_path}: {err}") from None
