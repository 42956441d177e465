"""What the depth networks can see of a settled garment in a capture folder: relief against noise.

    python benchmarks/bench_sample_relief.py data/captures [other/captures ...]

On the last frame of every drop (the settled pile), the floor's plane is fitted to the floor pixels
around the garment (inverse depth is linear in the pixel coordinates; the box is the garment's mask
padded by a quarter of its size), and the sensed depth is read as height above that plane. Prints, per
folder and shape, medians over the drops of: the floor's own scatter about the plane (5th and 95th
percentile, mm) and the garment's relief (median and 95th percentile of its pixels' height, mm), and
how many distinct depth values the garment's pixels take. Reads the captures only; writes nothing.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from cpdyn.synth.camera import height_above_floor  # noqa: E402

SHAPES = ("pant", "shirt", "sweater", "towel", "tshirt")


def last_frame_relief(drop_dir: Path) -> dict:
    """Floor scatter and garment relief (mm) of one drop's last frame."""
    last = sorted((drop_dir / "depth").glob("*.png"))[-1]
    depth = cv2.imread(str(last), cv2.IMREAD_UNCHANGED).astype(float)
    garment = cv2.imread(str(drop_dir / "mask" / last.name), cv2.IMREAD_UNCHANGED) > 0
    rows, cols = np.nonzero(garment)
    pad_r, pad_c = max((rows.max() - rows.min()) // 4, 4), max((cols.max() - cols.min()) // 4, 4)
    box = (
        slice(max(rows.min() - pad_r, 0), rows.max() + pad_r + 1),
        slice(max(cols.min() - pad_c, 0), cols.max() + pad_c + 1),
    )
    depth, garment = depth[box], garment[box]
    height = height_above_floor(depth, garment)
    floor, on = ~garment & (depth > 0), garment & (depth > 0)
    return {
        "floor_p5": np.percentile(height[floor], 5),
        "floor_p95": np.percentile(height[floor], 95),
        "garment_p50": np.percentile(height[on], 50),
        "garment_p95": np.percentile(height[on], 95),
        "garment_levels": len(np.unique(depth[on])),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("captures", type=Path, nargs="+", help="capture folders (cpdyn synth output or the release)")
    args = ap.parse_args()
    print("last frame of each drop, median over drops; heights in mm above the fitted floor plane")
    print("| captures | shape | drops | floor p5 / p95 | garment median / p95 | depth levels on the garment |")
    print("| --- | --- | --- | --- | --- | --- |")
    for folder in args.captures:
        for shape in SHAPES:
            drops = sorted(d for d in folder.glob(f"{shape}_*/move*") if (d / "mask").is_dir())
            if not drops:
                continue
            stats = [last_frame_relief(d) for d in drops]
            med = {k: float(np.median([s[k] for s in stats])) for k in stats[0]}
            print(
                f"| {folder} | {shape} | {len(drops)} | {med['floor_p5']:+.1f} / {med['floor_p95']:+.1f} "
                f"| {med['garment_p50']:.1f} / {med['garment_p95']:.1f} | {med['garment_levels']:.0f} |"
            )


if __name__ == "__main__":
    main()
