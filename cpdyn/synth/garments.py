"""Garment sewing patterns, their cloth meshes and the default garment catalogue.

Each garment is a flat pattern (union of polygons, metres, x across, y along the
garment with y = 0 at the neck or waist) meshed as a single cloth sheet on a
regular grid. The weight in grams is ``areal density x meshed area x layers``:
a shirt is sewn from a front and a back panel (2 layers) that the simulator
models as one sheet carrying the mass of both.
"""

from __future__ import annotations

import math
import os
from dataclasses import asdict, dataclass, fields, replace
from functools import reduce
from pathlib import Path

import numpy as np
from matplotlib.path import Path as PolygonPath

from cpdyn.errors import CpdynError
from cpdyn.labels import DEFAULT_WEIGHT_THRESHOLDS_G, SHAPES, garment_id, weight_class_from_grams


@dataclass(frozen=True)
class Fabric:
    """Mechanical properties of one layer of a fabric, in SI units (see ``FABRICS`` for the sources)."""

    name: str
    tensile_stiffness_n_m: float  # force per unit width per unit strain, N/m
    bending_rigidity_un_m: float  # bending rigidity B, micro-newton metres (uN m^2 per m of width)
    damping_per_s: float  # mass-proportional damping rate of the cloth's motion, 1/s
    friction: float  # Coulomb friction against the floor and between layers
    thickness_mm: float  # one layer, at low pressure (KES-FB3 T0 at 0.5 gf/cm^2)


# One layer of each fabric of the study (the paper: cotton everywhere, acrylic/nylon sweaters).
# Bending rigidity and tensile stiffness are representative of the ranges that the Kawabata
# evaluation system (KES-FB) reports for these fabric types: Kawabata, S. (1980), *The
# Standardization and Analysis of Hand Evaluation*, 2nd ed., Textile Machinery Society of Japan;
# Hu, J. (2004), *Structure and Mechanics of Woven Fabrics*, Woodhead (KES bending B and tensile
# extension EMT at 500 gf/cm). B in gf cm^2/cm converts as 1 gf cm^2/cm = 98.1 uN m; the tensile
# stiffness is the secant 500 gf/cm / EMT (4.9 N/cm over the strain). Plain cotton shirting bends at
# B ~ 0.1 gf cm^2/cm and extends 3-5 %; denim and twill are 5-10x stiffer in bending; terry towelling
# lies between; jersey and acrylic knits bend like shirting or softer but extend 15-40 %.
# Cross-check: Peirce's bending length c = (B / (areal weight))^(1/3) comes out at 1.4-2.4 cm for
# the default garments, the range measured for cotton fabrics (Peirce, F. T. (1930), J. Textile
# Inst. 21, T377). Damping has no standard measurement: it is a chosen rate (1/s), larger for the
# knits, whose bending hysteresis (KES 2HB) is larger.
# Thickness: KES-FB3's T0 at 0.5 gf/cm^2 (Kawabata 1980; Hu 2004), representative values for the
# fabric types: shirting poplin 0.3 mm, single jersey 0.6 mm, 12-14 oz denim 0.9 mm, knitwear 2 mm,
# terry towelling 3 mm (its loops; ASTM D1777 gauges read the same range).
FABRICS: dict[str, Fabric] = {
    "cotton denim": Fabric("cotton denim", 16000.0, 59.0, 0.8, 0.6, 0.9),  # B 0.6 gf cm^2/cm, EMT 3 %
    "cotton shirting": Fabric("cotton shirting", 12000.0, 9.8, 0.6, 0.5, 0.3),  # B 0.1, EMT 4 %
    "acrylic-nylon knit": Fabric("acrylic-nylon knit", 1600.0, 14.7, 1.5, 0.6, 2.0),  # B 0.15, EMT 30 %
    "cotton terry": Fabric("cotton terry", 6000.0, 29.0, 1.0, 0.7, 3.0),  # B 0.3, EMT 8 %
    "cotton jersey": Fabric("cotton jersey", 2500.0, 3.9, 0.8, 0.5, 0.6),  # B 0.04, EMT 20 %
}
SHAPE_FABRIC = {
    "pant": "cotton denim",
    "shirt": "cotton shirting",
    "sweater": "acrylic-nylon knit",
    "towel": "cotton terry",
    "tshirt": "cotton jersey",
}


@dataclass(frozen=True)
class GarmentSpec:
    """One physical garment: its pattern parameters, fabric and colour."""

    shape: str
    number: int
    scale: float  # multiplies the shape's base pattern dimensions
    areal_density_gsm: float  # grams per square metre of one fabric layer
    layers: int
    fabric: str  # a name, for people: the numbers below are what the simulation uses
    tensile_stiffness_n_m: float  # one layer, N/m
    bending_rigidity_un_m: float  # one layer, uN m
    damping_per_s: float
    colour_rgb: tuple[float, float, float]  # base colour, 0..1 (never green)
    friction: float = 0.5
    sleeve_ratio: float = 1.0  # sleeve length relative to the shape's base pattern
    thickness_mm: float = 0.5  # one layer; the sheet is ``layers`` thick where it meets itself

    @property
    def garment_id(self) -> str:
        return garment_id(self.shape, self.number)

    def polygons(self) -> list[np.ndarray]:
        return pattern_polygons(self.shape, self.scale, self.sleeve_ratio)

    def area_m2(self) -> float:
        """Area of the pattern (one layer), m^2, independent of the simulation mesh."""
        return pattern_area_m2(self.polygons())

    def grams(self) -> float:
        return self.areal_density_gsm * self.area_m2() * self.layers

    def as_row(self, thresholds: tuple[float, float]) -> dict:
        row = asdict(self)
        grams = self.grams()
        row.update(
            garment=self.garment_id,
            area_m2=round(self.area_m2(), 5),
            grams=round(grams, 2),
            weight_class=weight_class_from_grams(grams, thresholds),
            colour_rgb=" ".join(f"{c:.3f}" for c in self.colour_rgb),
        )
        return row


def _rect(x0: float, y0: float, x1: float, y1: float) -> np.ndarray:
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float)


def pattern_polygons(shape: str, scale: float = 1.0, sleeve_ratio: float = 1.0) -> list[np.ndarray]:
    """The flat sewing pattern of a shape, as polygons whose union is the garment."""
    s = scale
    if shape == "towel":
        return [_rect(-0.24 * s, -0.84 * s, 0.24 * s, 0.0)]
    if shape == "pant":
        # waistband, seat and two legs with a gap between them
        return [
            _rect(-0.21 * s, -0.08 * s, 0.21 * s, 0.0),
            _rect(-0.23 * s, -0.32 * s, 0.23 * s, -0.08 * s),
            _rect(-0.23 * s, -1.00 * s, -0.025 * s, -0.32 * s),
            _rect(0.025 * s, -1.00 * s, 0.23 * s, -0.32 * s),
        ]
    if shape in ("shirt", "sweater", "tshirt"):
        body_w, body_h, sleeve_len, sleeve_h = {
            "shirt": (0.26, 0.76, 0.58, 0.20),
            "sweater": (0.27, 0.64, 0.56, 0.23),
            "tshirt": (0.25, 0.68, 0.19, 0.17),
        }[shape]
        w, h, sl, sh = body_w * s, body_h * s, sleeve_len * s * sleeve_ratio, sleeve_h * s
        # the shoulders slope down from the neck, the sleeves hang from the shoulder
        body = np.array([[-w, -h], [w, -h], [w, -0.05 * s], [0.08 * s, 0.0], [-0.08 * s, 0.0], [-w, -0.05 * s]])
        polys = [
            body,
            _rect(w - 0.01 * s, -0.05 * s - sh, w + sl, -0.05 * s),
            _rect(-w - sl, -0.05 * s - sh, -w + 0.01 * s, -0.05 * s),
        ]
        if shape == "shirt":
            # a collar band standing above the neckline, and a button placket
            polys.append(_rect(-0.09 * s, 0.0, 0.09 * s, 0.05 * s))
        if shape == "sweater":
            # ribbed hem and cuffs widen the outline a little
            polys.append(_rect(-w - 0.01 * s, -h - 0.05 * s, w + 0.01 * s, -h + 0.01 * s))
        return polys
    raise ValueError(f"unknown garment shape {shape!r}; expected one of {', '.join(SHAPES)}")


def _inside(polygons: list[np.ndarray], pts: np.ndarray, eps: float) -> np.ndarray:
    return reduce(
        np.logical_or,
        [
            PolygonPath(p).contains_points(pts, radius=eps) | PolygonPath(p[::-1]).contains_points(pts, radius=eps)
            for p in polygons
        ],
    )


def pattern_area_m2(polygons: list[np.ndarray], resolution: float = 0.002) -> float:
    """Area of the union of polygons, by counting cell centres on a fine grid."""
    allpts = np.concatenate(polygons)
    (xmin, ymin), (xmax, ymax) = allpts.min(0), allpts.max(0)
    xs = np.arange(xmin + resolution / 2, xmax, resolution)
    ys = np.arange(ymin + resolution / 2, ymax, resolution)
    gx, gy = np.meshgrid(xs, ys)
    return float(_inside(polygons, np.stack([gx.ravel(), gy.ravel()], 1), 0.0).sum()) * resolution * resolution


def mesh_pattern(polygons: list[np.ndarray], spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Mesh the union of polygons on a regular grid.

    Returns vertices (N, 2) in metres and triangles (M, 3) as vertex indices.
    A grid cell whose four corners are inside becomes two triangles; a cell with
    exactly three corners inside becomes one, which smooths the outline.
    """
    allpts = np.concatenate(polygons)
    (xmin, ymin), (xmax, ymax) = allpts.min(0), allpts.max(0)
    xs = np.arange(xmin, xmax + spacing * 0.5, spacing)
    ys = np.arange(ymin, ymax + spacing * 0.5, spacing)
    gx, gy = np.meshgrid(xs, ys)
    pts = np.stack([gx.ravel(), gy.ravel()], axis=1)
    eps = 1e-6 * spacing
    inside = _inside(polygons, pts, eps)
    inside = inside.reshape(gx.shape)
    ny, nx = inside.shape
    index = -np.ones(inside.shape, dtype=np.int64)
    index[inside] = np.arange(int(inside.sum()))
    faces = []
    for j in range(ny - 1):
        for i in range(nx - 1):
            a, b, c, d = index[j, i], index[j, i + 1], index[j + 1, i + 1], index[j + 1, i]
            corners = [a, b, c, d]
            n_in = sum(k >= 0 for k in corners)
            if n_in == 4:
                faces += [(a, b, c), (a, c, d)]
            elif n_in == 3:
                faces.append(tuple(k for k in corners if k >= 0))
    faces = np.array(faces, dtype=np.int64).reshape(-1, 3)
    used = np.unique(faces)
    remap = -np.ones(int(inside.sum()), dtype=np.int64)
    remap[used] = np.arange(len(used))
    return pts[inside.ravel()][used], remap[faces]


def _spec(shape, n, scale, gsm, layers, stiffer, colour):
    """A garment of the shape's fabric; ``stiffer`` scales its stretch and bending stiffness (garments differ)."""
    f = FABRICS[SHAPE_FABRIC[shape]]
    return GarmentSpec(
        shape,
        n,
        scale,
        gsm,
        layers,
        f.name,
        round(f.tensile_stiffness_n_m * stiffer, 1),
        round(f.bending_rigidity_un_m * stiffer, 2),
        f.damping_per_s,
        colour,
        f.friction,
        thickness_mm=f.thickness_mm,
    )


# The default catalogue mirrors the class mix of the real dataset (garment 1 of each
# shape is the test garment): pant M H H H, shirt M M M M, sweater H H H H,
# towel L L L L, t-shirt L L M L. Fabrics: ``SHAPE_FABRIC``; each garment's stiffness is its
# fabric's times a factor (garments of one shape differ).
DEFAULT_CATALOGUE: tuple[GarmentSpec, ...] = (
    _spec("pant", 1, 0.95, 300, 2, 1.0, (0.20, 0.25, 0.55)),
    _spec("pant", 2, 1.00, 420, 2, 1.5, (0.12, 0.16, 0.38)),
    _spec("pant", 3, 1.05, 380, 2, 1.25, (0.55, 0.45, 0.30)),
    _spec("pant", 4, 0.98, 450, 2, 1.62, (0.15, 0.15, 0.15)),
    _spec("shirt", 1, 1.00, 190, 2, 1.0, (0.92, 0.92, 0.95)),
    _spec("shirt", 2, 1.05, 170, 2, 0.8, (0.60, 0.75, 0.95)),
    _spec("shirt", 3, 0.95, 215, 2, 1.2, (0.85, 0.30, 0.30)),
    _spec("shirt", 4, 1.00, 200, 2, 1.07, (0.95, 0.85, 0.55)),
    _spec("sweater", 1, 1.00, 330, 2, 1.0, (0.55, 0.10, 0.15)),
    _spec("sweater", 2, 1.05, 300, 2, 0.89, (0.25, 0.25, 0.30)),
    _spec("sweater", 3, 0.95, 360, 2, 1.11, (0.85, 0.80, 0.70)),
    _spec("sweater", 4, 1.00, 340, 2, 1.06, (0.20, 0.30, 0.60)),
    _spec("towel", 1, 1.00, 380, 1, 1.0, (0.95, 0.60, 0.20)),
    _spec("towel", 2, 0.92, 420, 1, 1.17, (0.90, 0.90, 0.90)),
    _spec("towel", 3, 1.05, 330, 1, 0.83, (0.80, 0.20, 0.55)),
    _spec("towel", 4, 0.95, 360, 1, 1.0, (0.30, 0.55, 0.85)),
    _spec("tshirt", 1, 1.00, 145, 2, 1.0, (0.95, 0.95, 0.95)),
    _spec("tshirt", 2, 0.95, 150, 2, 1.08, (0.10, 0.10, 0.12)),
    _spec("tshirt", 3, 1.20, 190, 2, 1.25, (0.85, 0.15, 0.15)),
    _spec("tshirt", 4, 1.00, 140, 2, 1.0, (0.95, 0.80, 0.20)),
)


def catalogue_table(specs=DEFAULT_CATALOGUE, thresholds=DEFAULT_WEIGHT_THRESHOLDS_G) -> list[dict]:
    return [s.as_row(thresholds) for s in specs]


# ``cpdyn synth --catalogue FILE``: a CSV with the columns of the catalogue.csv that synth writes.
_SPEC_FIELDS = {f.name: f for f in fields(GarmentSpec)}
# what a garment on a 2 m floor patch under a 1.35 m camera can be; far outside, the mesh alone would not fit in
# memory (scale 1000: a 700 m towel)
SPEC_BOUNDS = {
    "scale": (0.2, 3.0, "times the shape's base pattern; 1 is a typical adult garment"),
    "areal_density_gsm": (10.0, 2000.0, "grams per square metre of one layer; fabrics are 30..600"),
    "tensile_stiffness_n_m": (1.0, 1e6, "N/m of one layer; fabrics are 1e2..1e5"),
    "bending_rigidity_un_m": (0.01, 1e5, "uN m of one layer; fabrics are 1..1e3"),
    "damping_per_s": (0.0, 100.0, "per second"),
    "friction": (0.0, 2.0, "a Coulomb coefficient"),
    "sleeve_ratio": (0.1, 3.0, "times the shape's base sleeve"),
    "thickness_mm": (0.05, 20.0, "mm of one layer; fabrics are 0.1..5"),
}
DERIVED_COLUMNS = ("garment", "area_m2", "grams", "weight_class")  # written by synth, recomputed on reading


def _parse_value(name: str, text: str):
    if name == "shape":
        if text not in SHAPES:
            raise ValueError(f"unknown shape {text!r}; expected one of {', '.join(SHAPES)}")
        return text
    if name == "fabric":
        return text
    if name == "colour_rgb":
        parts = text.replace(",", " ").split()
        rgb = tuple(float(p) for p in parts)
        if len(rgb) != 3 or not all(0.0 <= c <= 1.0 for c in rgb):
            raise ValueError(f"colour_rgb must be three numbers in 0..1 separated by spaces, got {text!r}")
        return rgb
    if name in ("number", "layers"):
        value = float(text)
        if value != int(value) or not 1 <= value <= (99 if name == "number" else 8):
            raise ValueError(f"{name} must be a whole number in 1..{99 if name == 'number' else 8}, got {text!r}")
        return int(value)
    value = float(text)
    if not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number, got {text!r}")
    if name in SPEC_BOUNDS:
        lo, hi, why = SPEC_BOUNDS[name]
        if not lo <= value <= hi:
            raise ValueError(f"{name} must be in {lo:g}..{hi:g} ({why}), got {text!r}")
    if name in ("damping_per_s", "friction"):
        if value < 0:
            raise ValueError(f"{name} must be >= 0, got {text!r}")
    elif value <= 0:
        raise ValueError(f"{name} must be > 0, got {text!r}")
    return value


def read_catalogue(path: str | os.PathLike) -> list[GarmentSpec]:
    """Garments from a catalogue CSV; a column left out (or an empty cell) takes the default garment's value.

    The default is the default catalogue's garment of the same shape and number, or of number 1.
    Required columns: ``shape`` and ``number``. ``garment``, ``area_m2``, ``grams`` and ``weight_class``
    are what synth writes; they are recomputed (``garment``, when given, must be ``{shape}_{number}``).
    Every problem raises ``CpdynError`` naming the file, the line and the column.
    """
    from cpdyn.capture_import.label_files import read_catalogue_table

    path = Path(path)
    table = read_catalogue_table(path, CpdynError)
    header = list(table.columns)
    unknown = [c for c in header if c not in _SPEC_FIELDS and c not in DERIVED_COLUMNS]
    if unknown:
        raise CpdynError(
            f"{path}: line 1: unknown column(s) {', '.join(map(repr, unknown))}; the columns are "
            f"{', '.join(list(_SPEC_FIELDS) + list(DERIVED_COLUMNS))}"
        )
    missing = [c for c in ("shape", "number") if c not in header]
    if missing:
        raise CpdynError(
            f"{path}: line 1: missing required column(s) {', '.join(missing)}; every row needs its shape and number"
        )
    specs: list[GarmentSpec] = []
    seen: dict[str, int] = {}
    for line, row in zip(table.index + 2, table.to_dict("records"), strict=True):
        cells = {h: str(c).strip() for h, c in row.items()}
        values = {}
        for name in ("shape", "number"):
            if not cells[name]:
                raise CpdynError(f"{path}: line {line}, column {name}: empty; every garment needs its {name}")
        for name, cell in cells.items():
            if name in DERIVED_COLUMNS or not cell:
                continue
            try:
                values[name] = _parse_value(name, cell)
            except ValueError as exc:
                raise CpdynError(f"{path}: line {line}, column {name}: {exc}") from None
        gid = f"{values['shape']}_{values['number']}"
        if cells.get("garment") and cells["garment"] != gid:
            raise CpdynError(
                f"{path}: line {line}, column garment: {cells['garment']!r} does not match shape and number ({gid})"
            )
        if gid in seen:
            raise CpdynError(
                f"{path}: line {line}, column number: garment {gid} is already on line {seen[gid]}; give each garment "
                "its own number"
            )
        seen[gid] = line
        base = next((g for g in DEFAULT_CATALOGUE if g.shape == values["shape"] and g.number == values["number"]), None)
        base = base or next(g for g in DEFAULT_CATALOGUE if g.shape == values["shape"] and g.number == 1)
        specs.append(replace(base, **values))
    if not specs:
        raise CpdynError(f"{path}: the catalogue has a header but no garments; add one row per garment")
    return specs
