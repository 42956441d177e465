"""Step 5's figures: the moving average over test sequences, the early decision, the accuracy per phase of
the drop."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import seaborn as sns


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
