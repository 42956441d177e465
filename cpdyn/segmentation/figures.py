"""Step 2's figures: capture strips (RGB, depth, mask, masked depth) and the segmentation's IoU."""

from __future__ import annotations

import cv2
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import seaborn as sns

from cpdyn import stage_files as files
from cpdyn.figures import depth_to_colour, pick_frames
from cpdyn.labels import SHAPES
from cpdyn.segmented import load_segmented


def capture_strip(video_rows: pd.DataFrame, segmented_path: str | None, n_frames: int = 6, title: str = ""):
    """Rows RGB, depth, mask, masked depth over one drop (raw frames; the last two from segmentation)."""
    rows = video_rows.sort_values("frame").reset_index(drop=True)
    idx = pick_frames(len(rows), n_frames)
    seg = load_segmented(segmented_path) if segmented_path else None
    panels = [("RGB", []), ("depth", []), ("mask", []), ("masked depth (model input)", [])]
    depth_all = [cv2.imread(rows.depth_path[i], cv2.IMREAD_UNCHANGED) for i in idx]
    depth_all = [d[..., 0] if d.ndim == 3 else d for d in depth_all]
    valid = np.concatenate([d[d > 0] for d in depth_all]) if any((d > 0).any() for d in depth_all) else np.array([1])
    lo, hi = np.percentile(valid, 1), np.percentile(valid, 99)
    for j, i in enumerate(idx):
        panels[0][1].append(cv2.cvtColor(cv2.imread(rows.rgb_path[i], cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB))
        panels[1][1].append(depth_to_colour(depth_all[j], lo, hi))
        if seg is not None:
            panels[2][1].append(seg["mask"][i])
            panels[3][1].append(depth_to_colour(seg["depth"][i]))
    panels = [p for p in panels if p[1]]
    col_w = 1.9
    ratios = [images[0].shape[0] / images[0].shape[1] for _, images in panels]
    fig, axes = plt.subplots(
        len(panels),
        len(idx),
        figsize=(col_w * len(idx), col_w * sum(ratios) + 0.6),
        squeeze=False,
        gridspec_kw={"height_ratios": ratios},
    )
    for r, (name, images) in enumerate(panels):
        for c, img in enumerate(images):
            ax = axes[r, c]
            ax.imshow(img, cmap="gray" if img.ndim == 2 else None)
            ax.set_xticks([]), ax.set_yticks([])
            if r == 0:
                ax.set_title(f"frame {int(rows.frame[idx[c]])}", fontsize=8)
            if c == 0:
                ax.set_ylabel(name, fontsize=8)
    fig.suptitle(title, fontsize=10, x=0.01, ha="left")
    fig.tight_layout()
    return fig


def iou_distribution(frames: pd.DataFrame, target: float = 0.95):
    """Histogram of per-frame IoU against the ground-truth masks, one colour per shape (``frames``: the
    segmentation's rows with a ``shape`` column)."""
    data = frames.dropna(subset=["iou"])
    fig, ax = plt.subplots(figsize=(7, 3))
    sns.histplot(
        data=data,
        x="iou",
        hue="shape",
        hue_order=[s for s in SHAPES if s in set(data["shape"])],
        multiple="stack",
        bins=30,
        ax=ax,
    )
    ax.axvline(target, color="k", ls="--", lw=1)
    ax.text(target, ax.get_ylim()[1] * 0.95, f" target {target}", fontsize=8, va="top")
    ax.axvline(data["iou"].mean(), color="tab:red", lw=1)
    ax.text(
        data["iou"].mean(),
        ax.get_ylim()[1] * 0.8,
        f" mean {data['iou'].mean():.3f}",
        fontsize=8,
        va="top",
        color="tab:red",
    )
    ax.set_xlabel("IoU of the HSV mask against the simulator's garment mask (per frame)")
    ax.set_ylabel("frames")
    fig.tight_layout()
    return fig


def shape_strips(videos: pd.DataFrame, segment_dir: str, n_frames: int = 8):
    """One strip per shape (its first video): RGB the model sees above its masked depth, at frames
    spread over the drop."""
    firsts = videos.drop_duplicates("shape").set_index("shape")["video_id"]
    shapes = [s for s in SHAPES if s in firsts.index]
    fig, axes = plt.subplots(2 * len(shapes), n_frames, figsize=(1.0 * n_frames, 1.05 * 2 * len(shapes)), squeeze=False)
    for r, shape in enumerate(shapes):
        seg = load_segmented(files.segmented_video(segment_dir, firsts[shape]))
        picks = pick_frames(len(seg["depth"]), n_frames)
        for c in range(n_frames):
            for k, img in enumerate(
                (
                    seg["rgb"][picks[c]] if c < len(picks) else None,
                    depth_to_colour(seg["depth"][picks[c]]) if c < len(picks) else None,
                )
            ):
                ax = axes[2 * r + k, c]
                ax.set_xticks([]), ax.set_yticks([])
                for side in ax.spines.values():
                    side.set_visible(False)
                if img is not None:
                    ax.imshow(img)
                if c == 0:
                    ax.set_ylabel(f"{shape}\n{'RGB' if k == 0 else 'depth'}", fontsize=8)
                if r == 0 and k == 0 and c < len(picks):
                    ax.set_title(f"frame {int(seg['frame'][picks[c]])}", fontsize=8)
    fig.tight_layout(h_pad=0.2, w_pad=0.2)
    return fig


def capture_strips(manifest: pd.DataFrame, segment_dir, n_frames: int = 6) -> list:
    """``capture_strip`` of the first drop of every shape in ``manifest``, in the shapes' order."""
    first = manifest.drop_duplicates("shape").set_index("shape")["video_id"]
    return [
        capture_strip(
            manifest[manifest.video_id == first[s]],
            files.segmented_video(segment_dir, first[s]),
            n_frames,
            f"{s}: {first[s]}",
        )
        for s in SHAPES
        if s in first.index
    ]
