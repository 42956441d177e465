"""Accuracies over runs (training seeds, or folds) as the tables print them: shared by step 3's Tables 1 and 2 and
the report's per-fold table. It imports no step, so that the report reads step 3's results without its training
code."""

from __future__ import annotations

import numpy as np
import pandas as pd


def over_runs(values: np.ndarray) -> str:
    """One cell of Table 1 or 2 (or the per-fold table) from a class's accuracy per run (a training seed, or a
    fold): the value, ``mean ± sd`` (the sample standard deviation) over the runs that have the class among their
    unseen garments, or empty where none has."""
    present = values[np.isfinite(values)]
    if len(present) == 0:
        return ""
    return f"{present[0]:.1f}" if len(present) == 1 else f"{present.mean():.1f} ± {present.std(ddof=1):.1f}"


def fold_table(by_fold: pd.DataFrame) -> pd.DataFrame:
    """The selected extractor's class-average single-frame accuracy (%) on the unseen garments of every fold
    (``extractor_by_fold.csv``: task, fold, class_avg_acc) for reading: one row per task, a column per fold, and
    with several folds ``mean ± std`` over them, as Tables 1 and 2 give it (``over_runs``)."""
    table = by_fold.pivot(index="task", columns="fold", values="class_avg_acc")
    values = table.to_numpy(dtype=float)  # the spread of the unrounded accuracies
    # correctly rounded, as every accuracy of the reports: 38.15, stored as 38.1499..., is 38.1 (numpy's round: 38.2)
    formatted = table.rename(columns=lambda k: f"fold {k}").map(lambda v: f"{v:.1f}" if np.isfinite(v) else "")
    formatted.columns.name = None
    if formatted.shape[1] > 1:
        formatted["mean ± sd"] = [over_runs(row) for row in values]
    return formatted
