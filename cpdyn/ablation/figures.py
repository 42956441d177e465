"""Step 3's figures: the learning curve of the selected extractor."""

from __future__ import annotations

import matplotlib.pyplot as plt
import pandas as pd
import seaborn as sns


def learning_curve_figure(table: pd.DataFrame, classes: dict[str, list[str]]):
    """Accuracy against training drops per garment: test (unseen garments, solid) and validation (dashed), per task;
    chance (dotted) over the ``classes`` present of each task."""
    fig, ax = plt.subplots(figsize=(5.6, 3.2))
    chance = {task: 1 / len(c) for task, c in classes.items() if c}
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
