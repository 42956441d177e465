"""Figures for the stage reports: capture strips and segmentation quality."""

from __future__ import annotations

import cv2
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import seaborn as sns

from cpdyn import stage_files as files
from cpdyn.labels import SHAPES
from cpdyn.segmentation import load_segmented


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


def ma_trace(probs: np.ndarray, classes, actual: str, title: str = "", ax=None, first_frame: int = 1):
    """The moving average of each class over one sequence (the paper's Fig. 3/4 right); the
    actual class is drawn thick."""
    from cpdyn.continuous import moving_average

    ma = moving_average(probs)
    if ax is None:
        _, ax = plt.subplots(figsize=(5, 2.8))
    x = np.arange(len(ma)) + first_frame
    for j, c in enumerate(classes):
        ax.plot(x, ma[:, j], lw=3 if c == actual else 1.2, label=c + (" (actual)" if c == actual else ""))
    ax.set_ylim(0, 1)
    ax.set_xlabel("frames seen")
    ax.set_ylabel("moving average")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=7, loc="upper right")
    ax.grid(alpha=0.3)
    return ax


def ma_traces(task: str, sequences: pd.DataFrame, window_probs: dict[str, np.ndarray], first_frame: int, title: str):
    """One panel per actual class: the moving average over the first test sequence of that class
    (``sequences``: video_id, actual, predicted; ``window_probs``: window probabilities per video)."""
    from cpdyn.labels import TASK_CLASSES

    classes = TASK_CLASSES[task]
    firsts = sequences.drop_duplicates("actual").set_index("actual")["video_id"]
    decided = sequences.set_index("video_id")["predicted"]
    shown = [c for c in classes if c in firsts.index]
    fig, axes = plt.subplots(1, len(shown), figsize=(3.6 * len(shown), 2.9), squeeze=False)
    for ax, c in zip(axes[0], shown):
        v = firsts[c]
        ma_trace(window_probs[v], classes, c, f"{v}\n→ {decided[v]}", ax=ax, first_frame=first_frame)
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def early_decision_curve(
    curves: dict[str, pd.DataFrame], early: dict[str, tuple[float, float]], chance: dict[str, float]
):
    """Accuracy of the MA decision against frames seen, one panel per task, with the early-stop
    operating point (mean frames used, accuracy) and chance."""
    fig, axes = plt.subplots(1, len(curves), figsize=(4.6 * len(curves), 3.2), squeeze=False)
    for ax, (task, curve) in zip(axes[0], curves.items(), strict=True):
        ax.plot(curve["frames"], 100 * curve["accuracy"], marker="o", ms=3, label="MA decision")
        frames_used, acc = early[task]
        ax.scatter([frames_used], [100 * acc], color="crimson", zorder=3, label="early-stop rule")
        ax.axhline(100 * chance[task], color="grey", ls="--", lw=1, label="chance")
        ax.set_ylim(0, 100)
        ax.set_xlabel("frames seen")
        ax.set_ylabel("accuracy over test sequences (%)")
        ax.set_title(task)
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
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


def learning_curve_figure(table: pd.DataFrame):
    """Accuracy against training drops per garment: test (unseen garments, solid) and validation (dashed), per task."""
    fig, ax = plt.subplots(figsize=(5.6, 3.2))
    chance = {"shape": 0.2, "weight": 1 / 3}
    for (task, g), colour in zip(table.groupby("task"), sns.color_palette("deep", 2)):
        ax.plot(g["train_drops"], 100 * g["test_acc"], "o-", color=colour, label=f"{task}: unseen garments")
        ax.plot(
            g["train_drops"], 100 * g["val_acc"], "s--", color=colour, alpha=0.6, label=f"{task}: validation garments"
        )
        ax.axhline(100 * chance.get(task, 0), color=colour, lw=0.8, ls=":")
    ax.set_xlabel("training drops per garment")
    ax.set_ylabel("single-frame accuracy (%)")
    ax.set_xticks(sorted(table["train_drops"].unique()))
    ax.set_ylim(0, 100)
    ax.legend(fontsize=7, loc="upper left")
    ax.set_title("Learning curve of the selected extractor (dotted: chance)", fontsize=9)
    fig.tight_layout()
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


def confusion_figures(matrices: dict[str, object]) -> list:
    """``confusion_heatmaps`` of each titled confusion matrix (``{title: ConfusionCounts}``)."""
    return [confusion_heatmaps(cm, title) for title, cm in matrices.items()]


def training_curve_figures(histories: dict[str, pd.DataFrame], groups: dict[str, list[str]]) -> list:
    """``training_curves`` of each titled history (``{title: history}``), the same panels for each."""
    return [training_curves(h, groups, title) for title, h in histories.items()]


def ma_traces_by_task(sequences: dict[str, pd.DataFrame], window_probs: dict[str, dict], first_frame: int) -> list:
    """``ma_traces`` of every task: one row of panels per task."""
    return [
        ma_traces(t, seq, window_probs[t], first_frame, f"{t}: moving average per window")
        for t, seq in sequences.items()
    ]


def phase_accuracy_figure(table: pd.DataFrame):
    """Accuracy on the unseen garments in each phase of the drop (``report.phase_accuracy``): one panel
    per task, a point and its 95 % interval per predictor and phase, chance dashed."""
    tasks = list(dict.fromkeys(table["task"]))
    predictors = list(dict.fromkeys(table["predictor"]))
    fig, axes = plt.subplots(1, len(tasks), figsize=(5.2 * len(tasks), 3.4), squeeze=False, sharey=True)
    colours = dict(zip(predictors, sns.color_palette("deep", len(predictors))))
    for ax, task in zip(axes[0], tasks):
        sub = table[table["task"] == task]
        phases = list(dict.fromkeys(sub["phase"]))
        x = {p: i for i, p in enumerate(phases)}
        for k, name in enumerate(predictors):
            rows = sub[sub["predictor"] == name]
            offset = (k - (len(predictors) - 1) / 2) * 0.18
            xs = [x[p] + offset for p in rows["phase"]]
            acc = rows["accuracy"].to_numpy()
            err = np.vstack([acc - rows["ci_low"].to_numpy(), rows["ci_high"].to_numpy() - acc])
            ax.errorbar(xs, acc, yerr=err, fmt="o-", lw=1, capsize=3, color=colours[name], label=name)
        ax.axhline(float(sub["chance"].iloc[0]), ls="--", color="grey", lw=1, label="chance")
        frames = sub.groupby("phase", sort=False)["frames"].max()
        ax.set_xticks(range(len(phases)), [f"{p}\n{int(frames[p])} frames" for p in phases], fontsize=8)
        ax.set_ylim(0, 100)
        ax.set_title(task, fontsize=10)
        ax.grid(axis="y", alpha=0.3)
    axes[0][0].set_ylabel("accuracy on unseen garments (%)")
    axes[0][-1].legend(fontsize=8, loc="lower right")
    fig.suptitle("When in the drop the networks tell (mean over test videos, 95 % bootstrap interval)", fontsize=9)
    fig.tight_layout()
    return fig
