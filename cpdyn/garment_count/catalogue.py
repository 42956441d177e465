"""The study's garments: a catalogue of ``per_shape`` garments of each shape, drawn with a seed from physical
ranges of size and fabric weight, with colours off the green background, and with weights spread over every
weight class the shape's fabric allows (light and heavy pants, light and heavy sweaters), so that the weight
class is not a proxy for the shape (``shape_prior_accuracy`` measures how much it still is)."""

from __future__ import annotations

import colorsys
import functools
from collections import Counter
from dataclasses import dataclass

import numpy as np

from cpdyn.labels import SHAPES, WEIGHT_CLASSES, weight_class_from_grams
from cpdyn.params_schema import check_fields, param
from cpdyn.synth.garments import FABRICS, SHAPE_FABRIC, GarmentSpec, pattern_area_m2, pattern_polygons

# Per shape: the pattern's scale (1: a typical adult garment) and its fabric's areal density (g/m^2 of one layer),
# and its layers. Denim is 200 (6 oz) to 450 (13 oz) g/m^2, shirting poplin 90-220, knitwear 150-400, terry
# 250-600, single jersey 120-220 (the fabric types' usual ranges).
RANGES = {
    "pant": {"scale": (0.75, 1.1), "gsm": (200.0, 450.0), "layers": 2},
    "shirt": {"scale": (0.85, 1.1), "gsm": (90.0, 220.0), "layers": 2},
    "sweater": {"scale": (0.85, 1.1), "gsm": (150.0, 400.0), "layers": 2},
    "towel": {"scale": (0.7, 1.2), "gsm": (250.0, 600.0), "layers": 1},
    "tshirt": {"scale": (0.85, 1.2), "gsm": (120.0, 220.0), "layers": 2},
}
STIFFNESS = (0.8, 1.6)  # a garment's stretch and bending stiffness, times its fabric's
GREEN_HUES = (0.15, 0.52)  # hues (0..1) the segmentation would take for the background: never drawn
CLASS_MARGIN = 0.05  # a drawn weight keeps this share of its class's span off the thresholds


@dataclass(frozen=True)
class CatalogueConfig:
    """What the garment-count study draws and simulates (``catalogue:``)."""

    per_shape: int = param(minimum=3, doc="garments of each shape in the catalogue")
    catalogue_seed: int = param(minimum=0, doc="draws the garments' sizes, fabrics, weights and colours")
    drops: int = param(minimum=1, doc="simulated drops of each garment")
    frames: int = param(minimum=1, doc="frames of a drop")
    fps: float = param(minimum=1, doc="frames per second")
    width: int = param(minimum=16, doc="image width (the Xtion's QQVGA is 160)")
    height: int = param(minimum=16, doc="image height")
    synth_seed: int = param(minimum=0, doc="the simulation's seed")

    def __post_init__(self):
        check_fields(self, "catalogue")


@functools.cache
def _unit_area(shape: str) -> float:
    return pattern_area_m2(pattern_polygons(shape, 1.0))


def _area(shape: str, scale: float) -> float:
    """The pattern's area at ``scale`` (it scales every dimension: the area by its square; ``CLASS_MARGIN`` keeps
    a drawn weight clear of the thresholds by more than the area grid's error)."""
    return _unit_area(shape) * scale**2


def reachable_classes(shape: str, thresholds: tuple[float, float]) -> dict[str, tuple[float, float]]:
    """The weight classes a garment of ``shape`` can have within ``RANGES``, each with the grams it spans there."""
    r = RANGES[shape]
    low = r["gsm"][0] * _area(shape, r["scale"][0]) * r["layers"]
    high = r["gsm"][1] * _area(shape, r["scale"][1]) * r["layers"]
    bounds = {"light": (0.0, thresholds[0]), "medium": thresholds, "heavy": (thresholds[1], np.inf)}
    out = {}
    for name in WEIGHT_CLASSES:
        lo, hi = max(low, bounds[name][0]), min(high, bounds[name][1])
        if hi > lo:
            margin = CLASS_MARGIN * (hi - lo)
            out[name] = (lo + margin, hi - margin)
    return out


def _colour(rng: np.random.Generator) -> tuple[float, float, float]:
    hue = rng.uniform(0.0, 1.0 - (GREEN_HUES[1] - GREEN_HUES[0]))
    hue = hue + (GREEN_HUES[1] - GREEN_HUES[0]) if hue >= GREEN_HUES[0] else hue
    rgb = colorsys.hsv_to_rgb(hue, rng.uniform(0.2, 0.9), rng.uniform(0.25, 0.95))
    return tuple(round(float(c), 3) for c in rgb)


def draw_catalogue(per_shape: int, seed: int, thresholds: tuple[float, float]) -> list[GarmentSpec]:
    """``per_shape`` garments of every shape (numbered 1..per_shape), drawn with ``seed``: each shape's garments
    take its reachable weight classes in turn (``reachable_classes``, in a seeded order), each a weight drawn
    within its class, a scale within ``RANGES`` and the areal density that gives that weight."""
    rng = np.random.default_rng(seed)
    specs = []
    for shape in SHAPES:
        r, fabric = RANGES[shape], FABRICS[SHAPE_FABRIC[shape]]
        classes = reachable_classes(shape, thresholds)
        order = [list(classes)[i] for i in rng.permutation(len(classes))]
        for number in range(1, per_shape + 1):
            lo, hi = classes[order[(number - 1) % len(order)]]
            for _ in range(1000):  # a scale whose areal density for the drawn weight is in the fabric's range
                grams, scale = rng.uniform(lo, hi), rng.uniform(*r["scale"])
                gsm = grams / (_area(shape, scale) * r["layers"])
                if r["gsm"][0] <= gsm <= r["gsm"][1]:
                    break
            else:
                raise RuntimeError(f"{shape}: no scale in {r['scale']} gives {grams:.0f} g")
            stiffer = rng.uniform(*STIFFNESS)
            specs.append(
                GarmentSpec(
                    shape,
                    number,
                    round(float(scale), 3),
                    round(float(gsm), 1),
                    r["layers"],
                    fabric.name,
                    round(fabric.tensile_stiffness_n_m * stiffer, 1),
                    round(fabric.bending_rigidity_un_m * stiffer, 2),
                    fabric.damping_per_s,
                    _colour(rng),
                    fabric.friction,
                    thickness_mm=fabric.thickness_mm,
                )
            )
    return specs


def shape_prior_accuracy(train: list[tuple[str, str]], test: list[tuple[str, str]]) -> float:
    """The shape-prior baseline for weight: each test item's (shape, weight class) predicted as its shape's most
    common weight class among the training items (ties: the lighter class); the share predicted right."""
    by_shape: dict[str, Counter] = {}
    for shape, weight in train:
        by_shape.setdefault(shape, Counter())[weight] += 1
    rank = {c: i for i, c in enumerate(WEIGHT_CLASSES)}

    def guess(shape):
        counts = by_shape.get(shape)
        return min(counts, key=lambda c: (-counts[c], rank[c])) if counts else None

    return float(np.mean([guess(s) == w for s, w in test])) if test else float("nan")


def weight_classes(specs: list[GarmentSpec], thresholds: tuple[float, float]) -> dict[str, str]:
    """garment id -> its weight class."""
    return {s.garment_id: weight_class_from_grams(s.grams(), thresholds) for s in specs}
