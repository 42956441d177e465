"""How a dropped garment settles: pile height per shape, with and without contact between layers.

    python benchmarks/bench_piles.py [--drops 4] [--figure docs/img/piles.png]

Each shape's garment 1 of the default catalogue, ``--drops`` drops of 4 s at 10 Hz (the bundled
sample's timing) on the default physics, once with layer contact (the default) and once with the
sheet passing through itself (as the generator did before). Prints, per shape, the medians over
the drops of the settled garment's centroid height and of its top (the 95th percentile of the
nodes' heights) above the floor, in millimetres, on the last frame. ``--figure`` also writes one
settled pile per shape, RGB and depth, at 320x240, with layer contact.
"""

from __future__ import annotations

import argparse
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from cpdyn.synth.camera import XtionCamera, height_above_floor  # noqa: E402
from cpdyn.synth.garments import DEFAULT_CATALOGUE  # noqa: E402
from cpdyn.synth.simulate import DropConfig, simulate_drop  # noqa: E402

SHAPES = ("pant", "shirt", "sweater", "towel", "tshirt")


def _garment(shape: str):
    return next(g for g in DEFAULT_CATALOGUE if g.shape == shape and g.number == 1)


def settle(job):
    """(shape, contact, drop) -> (shape, contact, centroid mm, top mm) on the last frame of a 4 s drop."""
    shape, contact, drop = job
    cfg = DropConfig(frames=40, fps=10.0, layer_contact=contact)
    rec = simulate_drop(_garment(shape), XtionCamera().scaled(64, 48), cfg, np.random.SeedSequence([7, drop]))
    return shape, contact, 1000 * rec.centroid_height_m[-1], 1000 * rec.top_height_m[-1]


def figure(path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, len(SHAPES), figsize=(2.6 * len(SHAPES), 4.6), constrained_layout=True)
    for k, shape in enumerate(SHAPES):
        rec = simulate_drop(
            _garment(shape),
            XtionCamera().scaled(320, 240),
            DropConfig(frames=40, fps=10.0),
            np.random.SeedSequence([7, 0]),
        )
        rows, cols = np.nonzero(rec.mask[-1])
        pad = 12
        box = (
            slice(max(rows.min() - pad, 0), rows.max() + pad),
            slice(max(cols.min() - pad, 0), cols.max() + pad),
        )
        depth = rec.depth_mm[-1][box].astype(float)
        garment = rec.mask[-1][box]
        relief = height_above_floor(depth, garment)  # against the floor's plane fitted around the pile
        axes[0, k].imshow(rec.rgb[-1][box])
        axes[0, k].set_title(f"{_garment(shape).garment_id}: top {1000 * rec.top_height_m[-1]:.0f} mm")
        im = axes[1, k].imshow(relief, cmap="viridis", vmin=-5, vmax=30)
        for ax in axes[:, k]:
            ax.set_xticks([])
            ax.set_yticks([])
    axes[0, 0].set_ylabel("RGB")
    axes[1, 0].set_ylabel("depth relief")
    fig.colorbar(im, ax=axes[1, :], shrink=0.8, label="mm above the floor (sensed)")
    fig.suptitle("Settled piles, 4 s after the grasp (layer contact, 320x240 Xtion depth)")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    print(f"figure: {path}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--drops", type=int, default=4)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--figure", type=Path, default=None)
    args = ap.parse_args()
    jobs = [(s, c, d) for s in SHAPES for c in (False, True) for d in range(args.drops)]
    with ProcessPoolExecutor(args.workers) as pool:
        results = list(pool.map(settle, jobs))
    print(f"settled garment, last frame of a 4 s drop, median of {args.drops} drops (mm above the floor)")
    print(
        "| shape | thickness (sheet) | centroid, through itself | centroid, layer contact | top, through itself "
        "| top, layer contact |"
    )
    print("| --- | --- | --- | --- | --- | --- |")
    for shape in SHAPES:
        g = _garment(shape)
        cells = []
        for column in (2, 3):
            for contact in (False, True):
                cells.append(np.median([r[column] for r in results if r[0] == shape and r[1] == contact]))
        print(
            f"| {shape} | {g.thickness_mm * g.layers:.1f} mm | {cells[0]:.1f} | {cells[1]:.1f} | {cells[2]:.1f} "
            f"| {cells[3]:.1f} |"
        )
    if args.figure:
        figure(args.figure)


if __name__ == "__main__":
    main()
