"""Garment sewing patterns, their cloth meshes and the default garment catalogue.

Each garment is a flat pattern (union of polygons, metres, x across, y along the
garment with y = 0 at the neck or waist) meshed as a single cloth sheet on a
regular grid. The weight in grams is ``areal density x meshed area x layers``:
a shirt is sewn from a front and a back panel (2 layers) that the simulator
models as one sheet carrying the mass of both.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from functools import reduce

import numpy as np
from matplotlib.path import Path as PolygonPath

from cpdyn.labels import SHAPES, weight_class_from_grams


@dataclass(frozen=True)
class GarmentSpec:
    """One physical garment: its pattern parameters, fabric and colour."""

    shape: str
    number: int
    scale: float  # multiplies the shape's base pattern dimensions
    areal_density_gsm: float  # grams per square metre of one fabric layer
    layers: int
    elastic_stiffness: float  # PyBullet mass-spring elastic stiffness
    bending_stiffness: float  # PyBullet bending-spring stiffness
    damping: float  # PyBullet spring damping stiffness
    colour_rgb: tuple[float, float, float]  # base colour, 0..1 (never green)
    friction: float = 0.8
    sleeve_ratio: float = 1.0  # sleeve length relative to the shape's base pattern

    @property
    def garment_id(self) -> str:
        return f"{self.shape}_{self.number}"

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
        polys = [body, _rect(w - 0.01 * s, -0.05 * s - sh, w + sl, -0.05 * s), _rect(-w - sl, -0.05 * s - sh, -w + 0.01 * s, -0.05 * s)]
        if shape == "shirt":
            # a collar band standing above the neckline, and a button placket
            polys.append(_rect(-0.09 * s, 0.0, 0.09 * s, 0.05 * s))
        if shape == "sweater":
            # ribbed hem and cuffs widen the outline a little
            polys.append(_rect(-w - 0.01 * s, -h - 0.05 * s, w + 0.01 * s, -h + 0.01 * s))
        return polys
    raise ValueError(f"unknown garment shape {shape!r}; expected one of {', '.join(SHAPES)}")


def _inside(polygons: list[np.ndarray], pts: np.ndarray, eps: float) -> np.ndarray:
    return reduce(np.logical_or, [PolygonPath(p).contains_points(pts, radius=eps) | PolygonPath(p[::-1]).contains_points(pts, radius=eps) for p in polygons])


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


def write_obj(path: str, vertices_xyz: np.ndarray, faces: np.ndarray, uv: np.ndarray | None = None) -> None:
    """Write a triangle mesh as Wavefront OBJ (what PyBullet's loadSoftBody reads)."""
    lines = [f"v {x:.5f} {y:.5f} {z:.5f}" for x, y, z in vertices_xyz]
    if uv is not None:
        lines += [f"vt {u:.5f} {v:.5f}" for u, v in uv]
        lines += [f"f {a + 1}/{a + 1} {b + 1}/{b + 1} {c + 1}/{c + 1}" for a, b, c in faces]
    else:
        lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces]
    with open(path, "w") as fh:
        fh.write("\n".join(lines) + "\n")


def _spec(shape, n, scale, gsm, layers, k_el, k_bend, damp, colour):
    return GarmentSpec(shape, n, scale, gsm, layers, k_el, k_bend, damp, colour)


# The default catalogue mirrors the class mix of the real dataset (garment 1 of each
# shape is the test garment): pant M H H H, shirt M M M M, sweater H H H H,
# towel L L L L, t-shirt L L M L. Cotton everywhere except the sweaters
# (acrylic/nylon knit: denser, stiffer in bending, more damped).
DEFAULT_CATALOGUE: tuple[GarmentSpec, ...] = (
    _spec("pant", 1, 0.95, 300, 2, 60, 4.0, 0.10, (0.20, 0.25, 0.55)),
    _spec("pant", 2, 1.00, 420, 2, 80, 6.0, 0.12, (0.12, 0.16, 0.38)),
    _spec("pant", 3, 1.05, 380, 2, 75, 5.0, 0.12, (0.55, 0.45, 0.30)),
    _spec("pant", 4, 0.98, 450, 2, 85, 6.5, 0.14, (0.15, 0.15, 0.15)),
    _spec("shirt", 1, 1.00, 190, 2, 50, 1.5, 0.08, (0.92, 0.92, 0.95)),
    _spec("shirt", 2, 1.05, 170, 2, 45, 1.2, 0.08, (0.60, 0.75, 0.95)),
    _spec("shirt", 3, 0.95, 215, 2, 55, 1.8, 0.09, (0.85, 0.30, 0.30)),
    _spec("shirt", 4, 1.00, 200, 2, 50, 1.6, 0.08, (0.95, 0.85, 0.55)),
    _spec("sweater", 1, 1.00, 330, 2, 90, 9.0, 0.25, (0.55, 0.10, 0.15)),
    _spec("sweater", 2, 1.05, 300, 2, 85, 8.0, 0.22, (0.25, 0.25, 0.30)),
    _spec("sweater", 3, 0.95, 360, 2, 95, 10.0, 0.28, (0.85, 0.80, 0.70)),
    _spec("sweater", 4, 1.00, 340, 2, 90, 9.5, 0.25, (0.20, 0.30, 0.60)),
    _spec("towel", 1, 1.00, 380, 1, 70, 3.0, 0.15, (0.95, 0.60, 0.20)),
    _spec("towel", 2, 0.92, 420, 1, 75, 3.5, 0.15, (0.90, 0.90, 0.90)),
    _spec("towel", 3, 1.05, 330, 1, 65, 2.5, 0.14, (0.80, 0.20, 0.55)),
    _spec("towel", 4, 0.95, 360, 1, 70, 3.0, 0.15, (0.30, 0.55, 0.85)),
    _spec("tshirt", 1, 1.00, 145, 2, 45, 1.2, 0.07, (0.95, 0.95, 0.95)),
    _spec("tshirt", 2, 0.95, 150, 2, 45, 1.3, 0.07, (0.10, 0.10, 0.12)),
    _spec("tshirt", 3, 1.20, 190, 2, 50, 1.5, 0.08, (0.85, 0.15, 0.15)),
    _spec("tshirt", 4, 1.00, 140, 2, 45, 1.2, 0.07, (0.95, 0.80, 0.20)),
)


def catalogue_table(specs=DEFAULT_CATALOGUE, thresholds=(180.0, 300.0)) -> list[dict]:
    return [s.as_row(thresholds) for s in specs]
