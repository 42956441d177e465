"""Shared fixtures: small capture folders written directly (no physics), in both layouts."""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest

os.environ.setdefault("MPLBACKEND", "Agg")

REPO = Path(__file__).resolve().parents[1]
GREEN_BGR = (56, 140, 41)


def _frame(h: int, w: int, t: int, rng: np.random.Generator):
    """A green scene with one red garment blob that moves with t; returns bgr, depth_mm, mask."""
    bgr = np.empty((h, w, 3), np.uint8)
    bgr[:] = GREEN_BGR
    depth = np.full((h, w), 1500, np.uint16)
    mask = np.zeros((h, w), np.uint8)
    cy, cx = h // 2 + t, w // 2
    cv2.ellipse(mask, (cx, cy), (w // 6, h // 5), 0, 0, 360, 255, -1)
    bgr[mask > 0] = (40, 40, 200)
    depth[mask > 0] = 1400 - 5 * t
    depth[0, :] = 0  # a missing row, as a real sensor has
    return bgr, depth, mask


def make_raw_capture(
    root: Path, garments=(("towel", 1), ("pant", 1)), drops: int = 1, frames: int = 5, size=(60, 80), seed: int = 0
) -> Path:
    h, w = size
    rng = np.random.default_rng(seed)
    root.mkdir(parents=True, exist_ok=True)
    (root / "session.json").write_text(json.dumps({"layout": "cpdyn-raw", "width": w, "height": h, "fps": 30.0}))
    cat = [
        {"garment": f"{s}_{n}", "shape": s, "number": n, "grams": 150.0 if s == "towel" else 320.0} for s, n in garments
    ]
    pd.DataFrame(cat).to_csv(root / "catalogue.csv", index=False)
    for shape, n in garments:
        for k in range(1, drops + 1):
            d = root / f"{shape}_{n}" / f"move{k}"
            for sub in ("rgb", "depth", "mask"):
                (d / sub).mkdir(parents=True, exist_ok=True)
            for f in range(1, frames + 1):
                bgr, depth, mask = _frame(h, w, f, rng)
                cv2.imwrite(str(d / "rgb" / f"{f:03d}.png"), bgr)
                cv2.imwrite(str(d / "depth" / f"{f:03d}.png"), depth)
                cv2.imwrite(str(d / "mask" / f"{f:03d}.png"), mask)
    return root


def make_release(
    root: Path,
    garments=(("pant", 1, "medium"), ("towel", 2, "light")),
    drops: int = 1,
    frames: int = 4,
    depth_bits: int = 8,
    with_csv: bool = True,
    original_repo: bool = False,
) -> Path:
    """The published layout: flat folders of *_depth_masked.png / *_rgb_masked.png (480x640) and split CSVs."""
    from cpdyn.labels import NUMBER_WORDS, SHAPES, WEIGHT_CLASSES

    depth_dir = root / "Database" / "Real" / "depth" if original_repo else root / "depth"
    rgb_dir = root / "Database" / "Real" / "rgb" if original_repo else root / "rgb"
    depth_dir.mkdir(parents=True, exist_ok=True)
    rgb_dir.mkdir(parents=True, exist_ok=True)
    rows = []
    rng = np.random.default_rng(1)
    for shape, n, weight in garments:
        for k in range(1, drops + 1):
            for f in range(1, frames + 1):
                bgr, depth, mask = _frame(480, 640, f, rng)
                masked_depth = np.where(mask > 0, depth, 0)
                if depth_bits == 8:
                    masked_depth = np.where(mask > 0, 255 - (masked_depth // 10) % 200, 0).astype(np.uint8)
                base = f"{shape}_{n}_move{k}_{f:03d}"
                cv2.imwrite(str(depth_dir / f"{base}_depth_masked.png"), masked_depth)
                cv2.imwrite(str(rgb_dir / f"{base}_rgb_masked.png"), bgr * (mask[..., None] > 0))
                sid = SHAPES.index(shape) if shape in SHAPES else 9
                rows.append(
                    [
                        f"{base}_depth_masked.png",
                        f"{shape}_{NUMBER_WORDS[n - 1]}",
                        shape.upper(),
                        weight,
                        sid,
                        sid + 1,
                        WEIGHT_CLASSES.index(weight),
                    ]
                )
    if with_csv:
        csv_dir = root / "csv_clothes" / "real" / "depth" if original_repo else root
        csv_dir.mkdir(parents=True, exist_ok=True)
        table = pd.DataFrame(rows, columns=["Name", "Clothing", "Category", "Weight", "ID", "No", "ID_W"])
        half = len(table) // 2
        table.iloc[:half].to_csv(csv_dir / "LOOD_25_full.csv", index=False)
        table.iloc[half:].to_csv(csv_dir / "LOOD_75_full.csv", index=False)
    return root


def tree_digest(root: Path) -> dict[str, str]:
    """sha256 of every file under root, with its mtime: proves raw data was not modified."""
    out = {}
    for p in sorted(root.rglob("*")):
        if p.is_file():
            out[str(p.relative_to(root))] = hashlib.sha256(p.read_bytes()).hexdigest() + f":{p.stat().st_mtime_ns}"
    return out


@pytest.fixture
def raw_capture(tmp_path):
    return make_raw_capture(tmp_path / "captures")


@pytest.fixture
def release(tmp_path):
    return make_release(tmp_path / "release")
