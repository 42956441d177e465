"""Drawing every step shares: depth as colour, frames spread over a drop, confusion heatmaps and training
curves. A step's own figures live with the step (``cpdyn.capture_import.figures``, ``cpdyn.segmentation.figures``,
``cpdyn.ablation.figures``, ``cpdyn.evaluation.figures``); this module imports no step."""

from __future__ import annotations

import cv2
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import seaborn as sns


def depth_to_colour(depth_mm: np.ndarray, lo: float | None = None, hi: float | None = None) -> np.ndarray:
    """Depth (uint16 mm, 0 = missing) as an RGB image; missing pixels are black."""
    valid = depth_mm > 0
    if not valid.any():
        return np.zeros(depth_mm.shape + (3,), np.uint8)
    lo = np.percentile(depth_mm[valid], 1) if lo is None else lo
    hi = np.percentile(depth_mm[valid], 99) if hi is None else hi
    scaled = np.clip((depth_mm.astype(np.float32) - lo) / max(hi - lo, 1.0), 0, 1)
    colour = cv2.applyColorMap((255 * (1 - scaled)).astype(np.uint8), cv2.COLORMAP_TURBO)[..., ::-1]
    return np.where(valid[..., None], colour, 0).astype(np.uint8)


def pick_frames(n_available: int, n: int) -> np.ndarray:
    return np.unique(np.linspace(0, n_available - 1, min(n, n_available)).round().astype(int))


def confusion_heatmaps(cm, title: str = ""):
    """Counts and row-normalised confusion matrix side by side (rows actual, columns predicted)."""
    classes = list(cm.classes)
    fig, axes = plt.subplots(1, 2, figsize=(4.2 + 1.3 * len(classes), 0.6 * len(classes) + 2.2))
    sns.heatmap(pd.DataFrame(cm.counts, classes, classes), annot=True, fmt="d", cmap="Blues", cbar=False, ax=axes[0])
    sns.heatmap(
        pd.DataFrame(100 * cm.row_normalised(), classes, classes),
        annot=True,
        fmt=".0f",
        cmap="YlGnBu",
        vmin=0,
        vmax=100,
        cbar_kws={"label": "% of the actual class"},
        ax=axes[1],
    )
    for ax, sub in zip(axes, ("counts", "row-normalised (%)"), strict=True):
        ax.set_xlabel("predicted")
        ax.set_ylabel("actual")
        ax.set_title(sub)
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def training_curves(history: pd.DataFrame, groups: dict[str, list[str]], title: str = "", x: str = "epoch"):
    """One panel per group of history columns (e.g. {"accuracy": [train_acc, val_acc]})."""
    fig, axes = plt.subplots(1, len(groups), figsize=(4.2 * len(groups), 3.0), squeeze=False)
    for ax, (name, cols) in zip(axes[0], groups.items(), strict=True):
        for c in cols:
            if c in history:
                ax.plot(history[x], history[c], marker="o", ms=3, label=c)
        ax.set_xlabel(x)
        ax.set_title(name)
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def confusion_figures(matrices: dict[str, object]) -> list:
    """``confusion_heatmaps`` of each titled confusion matrix (``{title: ConfusionCounts}``)."""
    return [confusion_heatmaps(cm, title) for title, cm in matrices.items()]


def training_curve_figures(histories: dict[str, pd.DataFrame], groups: dict[str, list[str]]) -> list:
    """``training_curves`` of each titled history (``{title: history}``), the same panels for each."""
    return [training_curves(h, groups, title) for title, h in histories.items()]
