"""Step 5's files: the windows, sequences and beliefs tables, the plots' data, the metrics, the summary,
the motion tests and the accuracy per phase of the drop."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pandas as pd

from cpdyn import stage_files as files
from cpdyn.atomic import write_csv, write_json
from cpdyn.config import ContinuousConfig
from cpdyn.evaluation.pooling import Evaluation, sequences_table
from cpdyn.labels import TASK_CLASSES
from cpdyn.tables import read_stage_table


def window_table(window_probs: dict[str, dict[str, np.ndarray]], window: int) -> pd.DataFrame:
    """One row per task, test video and window: its last frame and each class's probability."""
    rows = []
    for task, probs in window_probs.items():
        classes = TASK_CLASSES[task]
        for v, p in probs.items():
            for i, row in enumerate(p):
                rows.append(
                    {
                        "task": task,
                        "video_id": v,
                        "window": i + 1,
                        "last_frame": i + window,
                        **{f"p_{c}": round(float(x), 6) for c, x in zip(classes, row)},
                    }
                )
    return pd.DataFrame(rows)


def write_outputs(
    ev: Evaluation,
    window: int,
    out_dir,
    plots_dir,
    metrics_path,
    summary_path: str | os.PathLike,
    dynamics_path: str | os.PathLike,
) -> None:
    """``windows.csv``, ``sequences.csv``, the dynamics models' beliefs ``dynamics_frames.csv`` and the confusion counts
    ``confusions.json`` (``out_dir``),
    the confusion and early-decision plots of each task (``plots_dir``), the headline metrics
    (``metrics_path``), the whole summary with the baselines and intervals (``summary_path``) and the tests of
    the motion hypothesis per task and model (``dynamics_path``)."""
    for task, seq in ev.sequences.items():
        records = seq[["video_id", "actual", "predicted"]].to_dict("records")
        write_json(files.confusion_plot(plots_dir, task), records)
        write_csv(files.early_decision_plot(plots_dir, task), ev.curves[task].round(4))
    write_csv(Path(out_dir) / files.WINDOWS, window_table(ev.window_probs, window))
    write_csv(Path(out_dir) / files.SEQUENCES, sequences_table(ev.sequences))
    write_csv(Path(out_dir) / files.DYNAMICS_FRAMES, ev.dynamics_frames)
    write_json(Path(out_dir) / files.CONFUSIONS, ev.confusions())
    write_json(summary_path, ev.metrics())
    write_json(metrics_path, ev.headline_metrics())
    write_json(dynamics_path, ev.dynamics)


def write_phase_tables(cfg: ContinuousConfig, manifest_csv, ablation_dir, out_dir) -> None:
    """``phases.phase_tables`` from step 1's manifest, step 3's test predictions and the tables step 5 wrote in
    ``out_dir``, written there (``files.PHASE_ACCURACY``, ``files.DYNAMICS_PHASE_ACCURACY``; header only without
    ground truth)."""
    from cpdyn.phases import phase_tables
    from cpdyn.tables import MANIFEST_COLUMNS

    out = Path(out_dir)
    decisions, models = phase_tables(
        read_stage_table(manifest_csv, "import", MANIFEST_COLUMNS),
        ablation_dir,
        read_stage_table(out / files.WINDOWS, "continuous", ("video_id", "task")),
        read_stage_table(out / files.SEQUENCES, "continuous", ("video_id", "task")),
        read_stage_table(out / files.DYNAMICS_FRAMES, "continuous", ("model", "video_id")),
        n_boot=cfg.n_boot,
        seed=cfg.seed,
    )
    write_csv(out / files.PHASE_ACCURACY, decisions)
    write_csv(out / files.DYNAMICS_PHASE_ACCURACY, models)


def write_verdicts(ev: Evaluation, ablation_metrics: dict, targets, verdicts_path: str | os.PathLike) -> dict:
    """Step 5's verdicts (``verdicts.verdicts``: the motion's, the continuous decision's, the study's ``targets``,
    the validation shape one from step 3's ``ablation_metrics``) to ``verdicts_path``; returns them."""
    from cpdyn.evaluation.verdicts import noise_verdict, verdicts

    decided = verdicts(ev.dynamics, ev.metrics(), ablation_metrics.get("shape_val_acc"), targets)
    decided["noise"] = noise_verdict(ablation_metrics, len(ev.seeds), list(ev.metrics()))
    write_json(verdicts_path, decided)
    return decided
