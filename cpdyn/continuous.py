"""Continuous-perception decisions over a video (step 5's core, used by later stages).

The original study slides a 3-frame window one frame at a time and gets class
probabilities (softmax) for every window. At step i the moving average is
``MA_i = mean(p_1 .. p_i)``; the sequence's score per class is the mean of
``MA_1 .. MA_N`` and the decision is the class with the highest score.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from cpdyn.labels import DROP_PHASES, TASK_COLUMN
from cpdyn.metrics import ConfusionCounts, bootstrap_ci


def moving_average(probs: np.ndarray) -> np.ndarray:
    """``MA[i] = mean(probs[0..i])`` for window probabilities ``probs`` of shape [N, C]."""
    probs = np.asarray(probs, dtype=np.float64)
    if probs.ndim != 2 or len(probs) == 0:
        raise ValueError(f"expected window probabilities of shape [N, C] with N >= 1, got {probs.shape}")
    return np.cumsum(probs, axis=0) / np.arange(1, len(probs) + 1)[:, None]


def sequence_scores(probs: np.ndarray) -> np.ndarray:
    """The per-class score of a sequence: the mean of its moving averages MA_1..MA_N."""
    return moving_average(probs).mean(axis=0)


def sequence_decision(probs: np.ndarray) -> int:
    return int(np.argmax(sequence_scores(probs)))


class EarlyStopRule:
    """The early-stop rule, one window at a time: it fires at the first window where the same
    class has led the moving average by at least ``margin`` (over the runner-up) for ``patience``
    consecutive windows. Shared by ``early_stop`` (a whole sequence) and the streaming predictor."""

    def __init__(self, margin: float, patience: int):
        self.margin, self.patience = margin, patience
        self.windows, self.run, self.leader = 0, 0, -1
        self.fired_at: int | None = None  # 1-based window count when it fired

    def update(self, ma: np.ndarray) -> bool:
        """Feed MA_i (one row of ``moving_average``); True once the rule has fired."""
        self.windows += 1
        if self.fired_at is None:
            top2 = np.sort(ma)[-2:]
            if top2[1] - top2[0] >= self.margin:
                lead = int(np.argmax(ma))
                self.run = self.run + 1 if lead == self.leader else 1
                self.leader = lead
            else:
                self.run, self.leader = 0, -1
            if self.run >= self.patience:
                self.fired_at = self.windows
        return self.fired_at is not None


def early_stop(probs: np.ndarray, margin: float, patience: int) -> int:
    """Windows needed by the early-stop rule (``EarlyStopRule``) over a whole sequence: the 1-based
    window count where it fires; all windows if it never does."""
    ma = moving_average(probs)
    if ma.shape[1] < 2:
        return 1
    rule = EarlyStopRule(margin, patience)
    for row in ma:
        if rule.update(row):
            return rule.fired_at
    return len(ma)


def decision_after(probs: np.ndarray, n: int) -> int:
    """The decision having seen only the first ``n`` windows (scores = mean of MA_1..MA_n)."""
    return sequence_decision(np.asarray(probs)[:n])


def accuracy_by_windows(sequences: list[tuple[np.ndarray, int]]) -> pd.DataFrame:
    """Accuracy of the MA decision after 1, 2, ... windows, over sequences (probs, actual index).
    Sequences shorter than ``n`` keep their final decision."""
    longest = max((len(p) for p, _ in sequences), default=0)
    rows = []
    for n in range(1, longest + 1):
        ok = [decision_after(p, min(n, len(p))) == y for p, y in sequences]
        rows.append({"windows": n, "accuracy": float(np.mean(ok))})
    return pd.DataFrame(rows)


def majority_class(labels) -> str:
    """The most frequent label (ties broken by the first in sorted order, for determinism)."""
    counts = pd.Series(list(labels)).value_counts()
    return sorted(counts[counts == counts.max()].index)[0]


def shape_prior_weights(train_videos: pd.DataFrame) -> dict[str, str]:
    """The training-majority weight class of each shape (the shape-prior weight baseline)."""
    return {s: majority_class(g["weight_class"]) for s, g in train_videos.groupby("shape", sort=True)}


def sequence_table(
    window_probs: dict[str, np.ndarray],
    videos: pd.DataFrame,
    task: str,
    classes,
    margin: float,
    patience: int,
    window: int,
) -> pd.DataFrame:
    """One row per sequence: actual, MA decision, per-window accuracy, and the early-stop decision
    with the frames it used (window i's prediction needs frames 1..i+window-1)."""
    column = TASK_COLUMN[task]
    rows = []
    for v in videos.itertuples():
        probs = window_probs[v.video_id]
        if len(probs) == 0:
            continue
        actual = getattr(v, column)
        n_early = early_stop(probs, margin, patience)
        rows.append(
            {
                "video_id": v.video_id,
                "garment": v.garment,
                "shape": v.shape,
                "actual": actual,
                "predicted": classes[sequence_decision(probs)],
                "windows": len(probs),
                "window_acc": float(np.mean([classes[i] == actual for i in probs.argmax(1)])),
                "early_predicted": classes[decision_after(probs, n_early)],
                "early_windows": n_early,
                "early_frames": n_early + window - 1,
                "frames": len(probs) + window - 1,
            }
        )
    return pd.DataFrame(rows)


def garments_of(seq: pd.DataFrame) -> np.ndarray:
    """The garment of each sequence of ``seq`` (its ``garment`` column, else read from the video id
    ``{shape}_{n}_move{k}``): the clusters every interval of step 5 resamples."""
    if "garment" in seq.columns:
        return seq["garment"].to_numpy()
    return np.array([str(v).rsplit("_move", 1)[0] for v in seq["video_id"]])


def summarise_task(seq: pd.DataFrame, classes, n_boot: int, seed: int) -> dict:
    """Continuous accuracy with its bootstrap CI, per-window accuracy and the early-stop rule's figures; the
    intervals resample garments (``garments_of``)."""
    correct = (seq["actual"] == seq["predicted"]).to_numpy()
    early_ok = (seq["actual"] == seq["early_predicted"]).to_numpy()
    cm = ConfusionCounts(tuple(classes)).add(seq["actual"].tolist(), seq["predicted"].tolist())
    garments = garments_of(seq)
    lo, hi = bootstrap_ci(correct, n_boot, seed=seed, clusters=garments)
    elo, ehi = bootstrap_ci(early_ok, n_boot, seed=seed, clusters=garments)
    return {
        "sequences": int(len(seq)),
        "garments": int(len(set(garments))),
        "continuous_acc": round(float(correct.mean()), 4),
        "continuous_ci95": [round(lo, 4), round(hi, 4)],
        "continuous_class_avg_acc": round(float(np.nanmean(list(cm.per_class_accuracy().values()))), 4),
        "window_acc": round(float(seq["window_acc"].mean()), 4),
        "early_acc": round(float(early_ok.mean()), 4),
        "early_ci95": [round(elo, 4), round(ehi, 4)],
        "early_frames_mean": round(float(seq["early_frames"].mean()), 2),
        "frames_mean": round(float(seq["frames"].mean()), 2),
    }


def baselines(train_by_fold, test_seq: dict[str, pd.DataFrame], n_boot: int, seed: int) -> dict:
    """Chance, majority class (of the training videos) and, for weight, the shape-prior baseline: the
    training-majority weight class of the predicted shape (and of the true shape). ``train_by_fold``: fold ->
    that fold's training videos (or one table for a single fold); each test sequence (``fold`` column, else
    the only fold) is judged against its own fold's training videos. The intervals resample garments. Sequences
    of several training seeds (a ``seed`` column in both tasks' tables) read the shape their own seed predicted."""
    if isinstance(train_by_fold, pd.DataFrame):
        train_by_fold = {1: train_by_fold}

    def fold_of(seq: pd.DataFrame) -> pd.Series:
        if "fold" in seq.columns and set(seq["fold"]) <= set(train_by_fold):
            return seq["fold"]
        return pd.Series(next(iter(train_by_fold)), index=seq.index)

    ci = lambda ok, seq: [round(v, 4) for v in bootstrap_ci(ok, n_boot, seed=seed, clusters=garments_of(seq))]  # noqa: E731
    out: dict[str, dict] = {}
    for task, seq in test_seq.items():
        col, n_classes = TASK_COLUMN[task], seq["actual"].nunique()  # chance over the classes the data has
        majority = {f: majority_class(v[col]) for f, v in train_by_fold.items()}
        ok = (seq["actual"] == fold_of(seq).map(majority)).to_numpy()
        out[task] = {
            "chance": round(1 / n_classes, 4),
            "majority_class": _one_or_per_fold(majority),
            "majority_acc": round(float(ok.mean()), 4),
            "majority_ci95": ci(ok, seq),
        }
    if "weight" in test_seq:
        prior = {f: shape_prior_weights(v) for f, v in train_by_fold.items()}
        seq = test_seq["weight"]
        fold = fold_of(seq)
        true_shape_ok = np.array([prior[f].get(s) == a for f, s, a in zip(fold, seq["shape"], seq["actual"])])
        out["weight"]["shape_prior_true_shape_acc"] = round(float(true_shape_ok.mean()), 4)
        out["weight"]["shape_prior_true_shape_ci95"] = ci(true_shape_ok, seq)
        if "shape" in test_seq:
            keys = [k for k in ("seed", "video_id") if k in seq.columns and k in test_seq["shape"].columns]
            shapes = seq[keys].merge(test_seq["shape"][[*keys, "predicted"]], on=keys, how="left", validate="m:1")
            shapes = shapes["predicted"].to_numpy()
            ok = np.array([prior[f].get(s) == a for f, s, a in zip(fold, shapes, seq["actual"])])
            out["weight"]["shape_prior_predicted_shape_acc"] = round(float(ok.mean()), 4)
            out["weight"]["shape_prior_predicted_shape_ci95"] = ci(ok, seq)
        out["weight"]["shape_prior"] = _one_or_per_fold(prior)
    return out


def _one_or_per_fold(values: dict):
    """A baseline's choice (a class, or a shape -> class mapping): the value itself when every fold made the
    same choice, else fold -> value."""
    unique = list({repr(v): v for v in values.values()}.values())
    return unique[0] if len(unique) == 1 else {str(f): v for f, v in values.items()}


def _require_single_frames(seq: pd.DataFrame, have) -> None:
    """Every sequence of ``seq`` needs the single-frame network's predictions (video ids ``have``)."""
    missing = sorted(set(seq["video_id"]) - set(have))
    if missing:
        raise ValueError(
            f"no single-frame predictions for {len(missing)} test sequences (e.g. {missing[0]}): rerun the ablation "
            "stage"
        )


def paired_difference(
    seq: pd.DataFrame, single_frames: pd.DataFrame, n_boot: int, seed: int, level: float = 0.95
) -> dict:
    """Continuous minus single-frame accuracy on the same sequences, with a paired percentile bootstrap interval.

    Per sequence: 1/0 for the continuous decision, and the share of its frames the single-frame network
    gets right (``single_frames``: video_id, actual, predicted per frame). Resampling garments keeps each
    sequence's two numbers together."""
    single = (
        single_frames.assign(ok=(single_frames["actual"] == single_frames["predicted"]).astype(float))
        .groupby("video_id")["ok"]
        .mean()
    )
    _require_single_frames(seq, single.index)
    diff = (seq["actual"] == seq["predicted"]).astype(float).to_numpy() - single.reindex(seq["video_id"]).to_numpy()
    lo, hi = bootstrap_ci(diff, n_boot, level, seed=seed, clusters=garments_of(seq))  # resampling garments, pairs kept
    mean = float(diff.mean()) if len(diff) else float("nan")
    return {"continuous_minus_single": round(mean, 4), "continuous_minus_single_ci95": [round(lo, 4), round(hi, 4)]}


def frame_ma_correct(seq: pd.DataFrame, single_frames: pd.DataFrame, classes) -> np.ndarray:
    """1/0 per sequence of ``seq`` (in its order): is the moving-average decision over the single-frame network's
    own per-frame probabilities (``single_frames``: video_id, frame_index, ``p_<class>``) right?"""
    columns = [f"p_{c}" for c in classes]
    frames = single_frames.sort_values(["video_id", "frame_index"], kind="stable")
    decided = {v: classes[sequence_decision(g[columns].to_numpy())] for v, g in frames.groupby("video_id")}
    _require_single_frames(seq, decided)
    return np.array([decided[v] == a for v, a in zip(seq["video_id"], seq["actual"], strict=True)], float)


def paired_gain(a_ok: np.ndarray, b_ok: np.ndarray, n_boot: int, seed: int, level: float = 0.95, clusters=None) -> dict:
    """``mean(a - b)`` over the same sequences with its paired percentile bootstrap interval (resampling
    the sequences' ``clusters``, their garments, keeps each sequence's two outcomes together)."""
    diff = np.asarray(a_ok, float) - np.asarray(b_ok, float)
    lo, hi = bootstrap_ci(diff, n_boot, level, seed=seed, clusters=clusters)
    return {"mean": round(float(diff.mean()), 4) if len(diff) else float("nan"), "ci95": [round(lo, 4), round(hi, 4)]}


def motion_test(
    ok: dict[str, np.ndarray],
    frame_ma_ok: np.ndarray,
    early_ok: np.ndarray,
    n_boot: int,
    seed: int,
    clusters=None,
    readout_ok: np.ndarray | None = None,
) -> dict:
    """A dynamics model's test of the motion hypothesis on one task. ``ok``: 1/0 per sequence of its continuous
    decision with the frames fed as recorded, shuffled and reversed (``recorded``, ``shuffled``, ``reversed``);
    ``frame_ma_ok``: the single frames' moving average on the same sequences. The model beats averaging when
    its paired interval against ``frame_ma_ok`` lies above zero, and reads the order of the frames when the
    accuracy it loses under shuffled time has an interval above zero. ``clusters``: each sequence's garment,
    which the intervals resample. ``readout_ok``: the frame readout's decisions (the motion model without its
    change inputs) on the same sequences; the model beats that control when its paired interval lies above
    zero."""
    rec = np.asarray(ok["recorded"], float)
    lo, hi = bootstrap_ci(rec, n_boot, seed=seed, clusters=clusters)
    out = {
        "sequences": int(len(rec)),
        "continuous_acc": round(float(rec.mean()), 4) if len(rec) else float("nan"),
        "continuous_ci95": [round(lo, 4), round(hi, 4)],
        "early_acc": round(float(np.mean(early_ok)), 4) if len(early_ok) else float("nan"),
    }
    gain = paired_gain(rec, frame_ma_ok, n_boot, seed, clusters=clusters)
    out["minus_frame_ma"], out["minus_frame_ma_ci95"] = gain["mean"], gain["ci95"]
    for order in ("shuffled", "reversed"):
        lost = paired_gain(rec, ok[order], n_boot, seed, clusters=clusters)
        out[f"{order}_acc"] = round(float(np.mean(ok[order])), 4) if len(rec) else float("nan")
        out[f"minus_{order}"], out[f"minus_{order}_ci95"] = lost["mean"], lost["ci95"]
    out["beats_frame_ma"] = bool(out["minus_frame_ma_ci95"][0] > 0)
    out["reads_order"] = bool(out["minus_shuffled_ci95"][0] > 0)
    if readout_ok is not None:
        gain = paired_gain(rec, np.asarray(readout_ok, float), n_boot, seed, clusters=clusters)
        out["minus_readout"], out["minus_readout_ci95"] = gain["mean"], gain["ci95"]
        out["beats_readout"] = bool(out["minus_readout_ci95"][0] > 0)
    return out


def frame_moving_average(
    seq: pd.DataFrame, single_frames: pd.DataFrame, classes, n_boot: int, seed: int, level: float = 0.95
) -> dict:
    """The same moving-average decision on the single-frame network's own per-frame probabilities (no LSTM),
    on the same sequences, and the continuous (LSTM) decision minus it with a paired bootstrap interval:
    what the LSTM's dynamics add over averaging single frames.

    ``seq``: ``sequence_table`` (video_id, actual, predicted); ``single_frames``: video_id, frame_index and
    ``p_<class>`` per frame (step 3's test predictions of the task)."""
    frame_ok = frame_ma_correct(seq, single_frames, classes)
    lstm_ok = (seq["actual"] == seq["predicted"]).to_numpy(dtype=float)
    garments = garments_of(seq)
    lo, hi = bootstrap_ci(frame_ok, n_boot, level, seed=seed, clusters=garments)
    dlo, dhi = bootstrap_ci(lstm_ok - frame_ok, n_boot, level, seed=seed, clusters=garments)
    return {
        "frame_ma_acc": round(float(frame_ok.mean()), 4) if len(frame_ok) else float("nan"),
        "frame_ma_ci95": [round(lo, 4), round(hi, 4)],
        "continuous_minus_frame_ma": round(float((lstm_ok - frame_ok).mean()), 4) if len(frame_ok) else float("nan"),
        "continuous_minus_frame_ma_ci95": [round(dlo, 4), round(dhi, 4)],
    }


def phase_accuracy(predictions: dict[str, pd.DataFrame], phases: pd.DataFrame, n_boot: int, seed: int) -> pd.DataFrame:
    """Accuracy (%) on the unseen garments in each phase of the drop, per task and predictor.

    ``predictions``: predictor name -> rows of video_id, frame_index, task, actual, predicted (step 3's
    single frames, ``window_predictions``); ``phases``: ``frame_phases``. A phase's accuracy is the mean
    over videos of each video's accuracy in that phase, with a 95 % bootstrap interval that resamples
    garments (frames of one video, and the drops of one garment, are not independent). One row per task,
    predictor and phase, in the drop's order."""
    columns = ["task", "predictor", "phase", "videos", "frames", "accuracy", "ci_low", "ci_high", "chance"]
    rows = []
    for name, pred in predictions.items():
        joined = pred.merge(phases, on=["video_id", "frame_index"], how="inner")
        for task, sub in joined.groupby("task", sort=False):
            chance = 100 / sub["actual"].nunique()  # over the classes the data has
            for phase in [p for p in DROP_PHASES if p in set(sub["phase"])]:
                one = sub[sub["phase"] == phase]
                per_video = (one["actual"] == one["predicted"]).groupby(one["video_id"]).mean()
                garments = garments_of(pd.DataFrame({"video_id": per_video.index}))
                lo, hi = bootstrap_ci(per_video.to_numpy(), n_boot, seed=seed, clusters=garments)
                rows.append(
                    {
                        "task": task,
                        "predictor": name,
                        "phase": phase,
                        "videos": len(per_video),
                        "frames": len(one),
                        "accuracy": 100 * float(per_video.mean()),
                        "ci_low": 100 * lo,
                        "ci_high": 100 * hi,
                        "chance": chance,
                    }
                )
    return pd.DataFrame(rows, columns=columns)
