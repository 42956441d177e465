"""Step 5's stage: continuous perception of the unseen garments' videos, its baselines and its files.

For every task step 3 selected an extractor for, the frozen extractor and step 4's LSTM give the
class probabilities of every window of every test video (``cpdyn.dynamics``); the moving-average
decisions, the early-stop rule, the bootstrap intervals and the baselines are ``cpdyn.continuous``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from cpdyn import continuous as cp
from cpdyn import dynamics as dy
from cpdyn.ablation import RunSpec, confusion_from_predictions
from cpdyn.atomic import write_csv, write_json
from cpdyn.config import ContinuousConfig
from cpdyn.frames import load_videos
from cpdyn.labels import TASK_CLASSES
from cpdyn.metrics import accuracy_row
from cpdyn.tables import read_stage_table
from cpdyn.training import pick_device


@dataclass
class Evaluation:
    """Step 5's results per task: window probabilities per test video, one row per sequence, accuracy
    against windows seen, the summary and the baselines; and the test videos."""

    window_probs: dict[str, dict[str, np.ndarray]]
    sequences: dict[str, pd.DataFrame]
    curves: dict[str, pd.DataFrame]
    summary: dict[str, dict]
    baselines: dict[str, dict]
    test_videos: pd.DataFrame

    def metrics(self) -> dict:
        """Per task the whole summary with its baselines (``reports/continuous_summary.json``)."""
        return {t: {**self.summary[t], "baselines": self.baselines[t]} for t in self.summary}

    def headline_metrics(self) -> dict:
        """The few numbers ``dvc metrics show`` prints per task (``reports/metrics/continuous.json``)."""
        return {t: headline(m) for t, m in self.metrics().items()}


HEADLINE_KEYS = ("single_frame_acc", "frame_ma_acc", "continuous_acc", "continuous_minus_single", "early_acc")


def headline(task_metrics: dict) -> dict:
    """A task's headline numbers: single frame, continuous, their difference, the early stop and, for
    weight, the shape-prior baseline it must beat."""
    out = {k: task_metrics[k] for k in HEADLINE_KEYS if k in task_metrics}
    prior = task_metrics["baselines"].get("shape_prior_predicted_shape_acc")
    if prior is not None:
        out["shape_prior_acc"] = prior
    return out


def sequences_table(sequences: dict[str, pd.DataFrame]) -> pd.DataFrame:
    """The per-task sequence tables as one, with a ``task`` column (``sequences.csv``)."""
    return pd.concat([s.assign(task=t) for t, s in sequences.items()], ignore_index=True)


def evaluate(
    cfg: ContinuousConfig, videos_csv, segment_dir, ablation_dir, lstm_dir, device: str = "auto"
) -> Evaluation:
    """Continuous perception of every test video of step 3's split, against the single-frame network."""
    extractors = dy.load_extractors(ablation_dir)
    split_csv = Path(ablation_dir) / "split.csv"
    frame_pred = read_stage_table(Path(ablation_dir) / "test_predictions.csv", "ablation", ("video_id", "task"))
    ev = Evaluation({}, {}, {}, {}, {}, pd.DataFrame())
    target = pick_device(device)
    loaded = {}  # videos per extractor input (a joint network serves both tasks)
    for task, (net, state) in extractors.items():
        dy.freeze(net.to(target))  # the Linear-only head folded, as in step 4 and the streaming predictor
        lstm, _ = dy.load_lstm(Path(lstm_dir) / f"lstm_{task}.pt")
        lstm.to(target)
        key = (net.modality, net.depth_input)
        if key not in loaded:
            loaded[key] = load_videos(
                videos_csv, segment_dir, net.modality, split_csv=split_csv, depth_input=net.depth_input
            )
        data = loaded[key]
        test = data.subset("test")
        dy.check_window(cfg.window, {"test": test}, "continuous.window", needed=0)
        classes = TASK_CLASSES[task]
        probs = dy.videos_window_probabilities(lstm, net, task, test, cfg.window, cfg.precision)
        seq = cp.sequence_table(probs, test.videos, task, classes, cfg.margin, cfg.patience, cfg.window)
        labels = dict(zip(test.videos.video_id, test.labels(task)))
        curve = cp.accuracy_by_windows([(probs[v], labels[v]) for v in seq.video_id])
        curve.insert(1, "frames", curve["windows"] + cfg.window - 1)
        single = frame_pred[(frame_pred.run == RunSpec(**state["spec"]).name) & (frame_pred.task == task)]
        single_cm = confusion_from_predictions(single, task)
        ev.window_probs[task], ev.sequences[task], ev.curves[task] = probs, seq, curve
        ev.summary[task] = {
            "single_frame_acc": round(single_cm.accuracy(), 4),
            "single_frame_class_avg_acc": round(accuracy_row(single_cm)[-1] / 100, 4),
            **cp.summarise_task(seq, classes, cfg.n_boot, cfg.seed),
            **cp.paired_difference(seq, single, cfg.n_boot, cfg.seed),
            **cp.frame_moving_average(seq, single, classes, cfg.n_boot, cfg.seed),
        }
        ev.test_videos = test.videos
        train_videos = data.videos[data.videos.split == "train"]
    if extractors:
        ev.baselines = cp.baselines(train_videos, ev.sequences, cfg.n_boot, cfg.seed)
    return ev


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
    ev: Evaluation, window: int, out_dir, plots_dir, metrics_path, summary_path: str | os.PathLike
) -> None:
    """``windows.csv`` and ``sequences.csv`` (``out_dir``), the confusion and early-decision plots of each
    task (``plots_dir``), the headline metrics (``metrics_path``) and the whole summary with the
    baselines and intervals (``summary_path``)."""
    for task, seq in ev.sequences.items():
        records = seq[["video_id", "actual", "predicted"]].to_dict("records")
        write_json(Path(plots_dir) / f"confusion_{task}.json", records)
        write_csv(Path(plots_dir) / f"early_decision_{task}.csv", ev.curves[task].round(4))
    write_csv(Path(out_dir) / "windows.csv", window_table(ev.window_probs, window))
    write_csv(Path(out_dir) / "sequences.csv", sequences_table(ev.sequences))
    write_json(summary_path, ev.metrics())
    write_json(metrics_path, ev.headline_metrics())
