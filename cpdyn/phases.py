"""Step 5's accuracy in each phase of the drop (approach, lift, hold, fall, settled), from the simulator's
ground truth in step 1's manifest: step 3's single frames, the paper's LSTM windows, step 5's continuous
decision as it stands at each frame, and each of step 4's other models, each a mean over test videos with a
95 % bootstrap interval that resamples garments (``continuous.phase_accuracy``). ``phase_tables`` is what
step 5 writes; the report only lays the tables out."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from cpdyn import stage_files as files
from cpdyn.continuous import moving_average, phase_accuracy
from cpdyn.dynamics import registry
from cpdyn.labels import TASK_CLASSES

SINGLE_FRAME = "single frame (step 3)"


def phase_tables(
    manifest: pd.DataFrame,
    ablation_dir,
    windows: pd.DataFrame,
    sequences: pd.DataFrame,
    dynamics_frames: pd.DataFrame,
    *,
    n_boot: int,
    seed: int,
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(per phase: the single frames, the LSTM windows and the continuous decision so far; per phase: the
    single frames, the paper's LSTM windows and each of step 4's other models), ``phase_accuracy``'s rows;
    both empty when the captures carry no ground truth."""
    phases = frame_phases(manifest)
    if phases.empty:
        empty = phase_accuracy({}, phases, n_boot=n_boot, seed=seed)  # the columns, no row
        return empty, empty.copy()
    single = selected_frame_predictions(ablation_dir)
    lstm_windows = window_predictions(windows, sequences)
    decisions = {
        SINGLE_FRAME: single,
        "LSTM window (step 5)": lstm_windows,
        "continuous decision so far (step 5)": continuous_predictions(windows, sequences),
    }
    models = {
        SINGLE_FRAME: single,
        "paper's LSTM window": lstm_windows,
        **{
            registry.title(k): motion_frame_predictions(dynamics_frames, k)
            for k in dict.fromkeys(dynamics_frames["model"] if len(dynamics_frames) else [])
        },
    }
    return (
        phase_accuracy(decisions, phases, n_boot=n_boot, seed=seed),
        phase_accuracy(models, phases, n_boot=n_boot, seed=seed),
    )


def motion_frame_predictions(frames: pd.DataFrame, kind: str) -> pd.DataFrame:
    """One model's beliefs frame by frame (``dynamics_frames.csv``) as predictions: video_id, frame_index,
    task, actual, predicted (``phase_accuracy``'s input)."""
    columns = ["video_id", "frame_index", "task", "actual", "predicted"]
    if frames.empty:
        return pd.DataFrame(columns=columns)
    return frames[frames["model"] == kind][columns].reset_index(drop=True)


def frame_phases(manifest: pd.DataFrame) -> pd.DataFrame:
    """video_id, frame_index (the frame's position in its video, as steps 3 and 5 count) and phase, from
    step 1's manifest; empty when the captures carry no simulator ground truth (the published release)."""
    columns = ["video_id", "frame_index", "phase"]
    phase = manifest["phase"].fillna("").astype(str) if "phase" in manifest else pd.Series("", index=manifest.index)
    if not phase.str.len().any():
        return pd.DataFrame(columns=columns)
    m = manifest.assign(phase=phase).sort_values(["video_id", "frame"], kind="stable")
    return m.assign(frame_index=m.groupby("video_id").cumcount())[columns]


def window_predictions(windows: pd.DataFrame, sequences: pd.DataFrame) -> pd.DataFrame:
    """Step 5's LSTM windows as one prediction per window (its own, before the moving average), at the
    position of the last frame it saw: video_id, frame_index, task, actual, predicted."""
    parts = []
    for task, w in windows.groupby("task", sort=False):
        classes = TASK_CLASSES[task]
        actual = sequences[sequences.task == task].set_index("video_id")["actual"]
        probs = w[[f"p_{c}" for c in classes]].to_numpy(dtype=float)
        parts.append(
            pd.DataFrame(
                {
                    "video_id": w["video_id"].to_numpy(),
                    "frame_index": w["last_frame"].to_numpy(dtype=int) - 1,
                    "task": task,
                    "actual": w["video_id"].map(actual).to_numpy(),
                    "predicted": np.asarray(classes, dtype=object)[probs.argmax(1)],
                }
            )
        )
    columns = ["video_id", "frame_index", "task", "actual", "predicted"]
    return pd.concat(parts, ignore_index=True)[columns] if parts else pd.DataFrame(columns=columns)


def continuous_predictions(windows: pd.DataFrame, sequences: pd.DataFrame) -> pd.DataFrame:
    """Step 5's continuous decision as it stands after each window (``continuous.decision_after``: the
    mean of the moving averages so far), at the last frame that window saw; the last row of a video is its
    sequence decision. ``window_predictions`` of the windows with their probabilities replaced by that score."""
    parts = []
    for (task, _), w in windows.groupby(["task", "video_id"], sort=False):
        w = w.sort_values("last_frame")
        p = [f"p_{c}" for c in TASK_CLASSES[task]]
        scores = moving_average(moving_average(w[p].to_numpy(dtype=float)))  # mean of MA_1..MA_n
        parts.append(w.assign(**dict(zip(p, scores.T))))
    return window_predictions(pd.concat(parts, ignore_index=True) if parts else windows, sequences)


def selected_frame_predictions(ablation_dir: str | Path) -> pd.DataFrame:
    """Step 3's single-frame test predictions of the extractors handed to step 4 (each fold's
    ``selected.json``: the checkpoint of each task), every fold's unseen garments."""
    ablation_dir = Path(ablation_dir)
    runs = set()
    for fold in files.read_folds(ablation_dir):
        selected = files.read_selected(files.fold_dir(ablation_dir, fold))
        runs |= {(task, Path(name).stem) for task, name in selected.items()}
    pred = pd.read_csv(ablation_dir / files.TEST_PREDICTIONS)
    keep = [(t, r) in runs for t, r in zip(pred["task"], pred["run"], strict=True)]
    return pred[keep].reset_index(drop=True)
