"""The garment-count study's figures: accuracy on the fixed test garments against the training garments a shape,
with every run, each k's garments' interval, the fitted trend's band, the target and the baselines."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

from cpdyn.garment_count.run import MEASURES

BASELINE_STYLE = {"chance": ":", "majority": "-.", "shape_prior": "--"}


def curve_figure(metrics: dict):
    """One panel per task (rows) and measure (columns): each run's accuracy (dots), each k's mean with the
    95 % interval over the test garments (bars), the trend a + b ln k with its 95 % band, the target (red) and the
    task's baselines (grey)."""
    tasks = list(metrics["curve"])
    fig, axes = plt.subplots(len(tasks), len(MEASURES), figsize=(5.2 * len(MEASURES), 3.6 * len(tasks)), squeeze=False)
    for row, task in enumerate(tasks):
        for col, (measure, name) in enumerate(MEASURES.items()):
            ax = axes[row][col]
            m = metrics["curve"][task][measure]
            points, band = m["points"], m["trend"]["band"]
            ax.fill_between(band["k"], 100 * np.array(band["lo"]), 100 * np.array(band["hi"]), alpha=0.2, color="C0")
            ax.plot(band["k"], 100 * np.array(band["fit"]), color="C0", label="trend a + b ln k (95 % band)")
            for i, p in enumerate(points):
                jitter = p["k"] * (1 + 0.04 * (np.arange(len(p["by_run"])) - (len(p["by_run"]) - 1) / 2))
                ax.scatter(
                    jitter, 100 * np.array(p["by_run"]), s=14, color="C1", alpha=0.7, label="runs" if i == 0 else None
                )
            ks = [p["k"] for p in points]
            means = np.array([p["mean"] for p in points])
            lows, highs = (np.array([p["ci95"][j] for p in points]) for j in (0, 1))
            ax.errorbar(
                ks,
                100 * means,
                yerr=100 * np.array([means - lows, highs - means]),
                fmt="o",
                color="k",
                capsize=3,
                label="mean, 95 % CI over test garments",
            )
            ax.axhline(100 * m["trend"]["target"], color="C3", lw=1, label=f"target {100 * m['trend']['target']:.0f} %")
            for base, value in metrics["baselines"][task].items():
                ax.axhline(
                    100 * value, color="0.5", lw=1, ls=BASELINE_STYLE.get(base, ":"), label=base.replace("_", " ")
                )
            ax.set_xscale("log")
            ax.set_xticks(ks, [str(k) for k in ks])
            ax.minorticks_off()
            ax.set_ylim(0, 100)
            ax.set_xlabel("training garments of each shape (k)")
            ax.set_ylabel("accuracy on the unseen garments (%)")
            ax.set_title(f"{task}: {name}")
            if col == len(MEASURES) - 1:
                ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1))
    fig.tight_layout()
    return fig
