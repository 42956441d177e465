"""Step 1's figures: a thumbnail per garment, the fall after the release per weight class, the lifted
garments of a simulated session."""

from __future__ import annotations

import cv2
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import seaborn as sns

from cpdyn.labels import SHAPES


def thumbnails_by_shape(manifest: pd.DataFrame, per_shape: int = 4):
    """One RGB thumbnail (middle frame of drop 1) per garment, a row per shape."""
    garments = manifest.drop_duplicates("garment")[["shape", "garment"]]
    shapes = [s for s in SHAPES if s in set(garments["shape"])]
    fig, axes = plt.subplots(len(shapes), per_shape, figsize=(2.0 * per_shape, 1.7 * len(shapes)), squeeze=False)
    for r, shape in enumerate(shapes):
        names = garments[garments["shape"] == shape]["garment"].tolist()[:per_shape]
        for c in range(per_shape):
            ax = axes[r, c]
            ax.set_xticks([]), ax.set_yticks([])
            if c >= len(names):
                ax.axis("off")
                continue
            rows = manifest[manifest["garment"] == names[c]]
            rows = rows[rows["video_id"] == rows["video_id"].iloc[0]].sort_values("frame")
            mid = rows.iloc[len(rows) // 2]
            ax.imshow(cv2.cvtColor(cv2.imread(mid.rgb_path, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB))
            label = f"{names[c]} · {mid.weight_class}" + (f" {mid.grams:.0f} g" if mid.grams == mid.grams else "")
            ax.set_title(label, fontsize=8)
    fig.tight_layout()
    return fig


def fall_curves_figure(curves: pd.DataFrame, table: pd.DataFrame, fps: float):
    """Centroid height against time after the release, median and interquartile band per weight class."""
    fig, ax = plt.subplots(figsize=(6.4, 3.4))
    order = [c for c in ("light", "medium", "heavy", "unknown") if c in set(curves["weight_class"])]
    palette = dict(zip(("light", "medium", "heavy", "unknown"), sns.color_palette("viridis", 3) + [(0.5, 0.5, 0.5)]))
    data = curves.assign(t=curves["t_after_release_s"].round(6))
    sns.lineplot(
        data=data,
        x="t",
        y="centroid_height_m",
        hue="weight_class",
        hue_order=order,
        estimator="median",
        errorbar=("pi", 50),
        palette=palette,
        marker="o",
        ax=ax,
    )
    medians = table.groupby("weight_class")["half_drop_s"].median()
    counts = table.groupby("weight_class")["half_drop_s"].count()
    handles, labels = ax.get_legend_handles_labels()
    ax.legend(
        handles,
        [
            f"{c}: median {medians.get(c, float('nan')):.2f} s to half the drop ({counts.get(c, 0)} drops)"
            for c in labels
        ],
        fontsize=8,
        title=None,
    )
    ax.set_xlabel(f"time after the release (s), frames at {fps:g} Hz")
    ax.set_ylabel("garment centroid height (m)")
    ax.set_title("How the garments fall, per weight class (median and interquartile range over drops)", fontsize=9)
    fig.tight_layout()
    return fig


def lifted_frames_figure(frames: dict[str, tuple[np.ndarray, np.ndarray]], margin_px: int = 24):
    """One lifted frame per shape, each cropped (at full resolution) to the garment and the gripper above it."""
    n = len(frames)
    fig, axes = plt.subplots(1, n, figsize=(2.6 * n, 3.6), squeeze=False)
    for ax, (gid, (img, mask)) in zip(axes[0], frames.items()):
        h, w = mask.shape
        rows, cols = np.flatnonzero(mask.any(1)), np.flatnonzero(mask.any(0))
        r0, r1 = max(rows[0] - 3 * margin_px, 0), min(rows[-1] + margin_px, h)
        c0, c1 = max(cols[0] - margin_px, 0), min(cols[-1] + margin_px, w)
        ax.imshow(img[r0:r1, c0:c1])
        ax.set_title(f"{gid}: {c1 - c0}x{r1 - r0} px of {w}x{h}", fontsize=8)
        ax.set_xticks([]), ax.set_yticks([])
    fig.tight_layout()
    return fig
