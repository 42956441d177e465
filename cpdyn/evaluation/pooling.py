"""Step 5's statistics: the folds' (and the seeds') outcomes pooled into every figure of the evaluation,
its garment-level intervals and baselines (``cpdyn.continuous``), and the tests of the motion hypothesis."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from cpdyn import continuous as cp
from cpdyn.config import ContinuousConfig
from cpdyn.dynamics.registry import control_among, get_model
from cpdyn.evaluation.predict import ORDERS, TASK_OF_CLASSES, FoldOutcome
from cpdyn.labels import TASK_CLASSES
from cpdyn.metrics import ConfusionCounts, accuracy_row, bootstrap_ci, confusion_from_predictions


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
    dynamics: dict[str, dict[str, dict]] = field(default_factory=dict)  # task -> model -> motion_test
    dynamics_frames: pd.DataFrame = field(default_factory=pd.DataFrame)  # the models' beliefs frame by frame
    fold_summaries: dict[str, dict[str, dict]] = field(default_factory=dict)  # task -> fold -> its own summary
    verdicts: dict = field(default_factory=dict)  # what step 5 decided (``verdicts.verdicts``), once written
    seeds: list = field(default_factory=list)  # step 4's training seeds (the first one's models are the reference)

    def metrics(self) -> dict:
        """Per task the whole summary over the pooled folds with its baselines, and each fold's own summary
        (``reports/continuous_summary.json``)."""
        return {
            t: {**self.summary[t], "baselines": self.baselines[t], "folds": self.fold_summaries.get(t, {})}
            for t in self.summary
        }

    def confusions(self) -> dict[str, dict]:
        """Per task the confusion counts of the continuous decisions, one per test sequence (rows actual,
        columns predicted; ``confusions.json``)."""
        out = {}
        for task, seq in self.sequences.items():
            cm = ConfusionCounts(TASK_CLASSES[task]).add(seq.actual.tolist(), seq.predicted.tolist())
            out[task] = {"classes": list(cm.classes), "counts": cm.counts.tolist()}
        return out

    def headline_metrics(self) -> dict:
        """The few numbers ``dvc metrics show`` prints per task (``reports/metrics/continuous.json``)."""
        return {t: headline(m) for t, m in self.metrics().items()}


HEADLINE_KEYS = ("single_frame_acc", "frame_ma_acc", "continuous_acc", "continuous_minus_single", "early_acc")


def headline(task_metrics: dict) -> dict:
    """A task's headline numbers: how many unseen garments and sequences they pool, single frame, continuous,
    their difference, the early stop and, for weight, the shape-prior baseline it must beat."""
    out = {"test_garments": task_metrics.get("garments"), "test_sequences": task_metrics.get("sequences")}
    out.update({k: task_metrics[k] for k in HEADLINE_KEYS if k in task_metrics})
    prior = task_metrics["baselines"].get("shape_prior_predicted_shape_acc")
    if prior is not None:
        out["shape_prior_acc"] = prior
    return out


def sequences_table(sequences: dict[str, pd.DataFrame]) -> pd.DataFrame:
    """The per-task sequence tables as one, with a ``task`` column (``sequences.csv``)."""
    return pd.concat([s.assign(task=t) for t, s in sequences.items()], ignore_index=True)


def pool_folds(parts_by_seed: dict[int, list[FoldOutcome]], cfg: ContinuousConfig) -> Evaluation:
    """Every statistic of step 5 over the pooled test sequences of the folds (each fold's unseen garments; per
    training seed of step 4 its folds' parts): the summary, each fold's own (``Evaluation.fold_summaries``),
    the baselines (``summaries_over_seeds``) and the accuracy after each number of windows over every seed, and
    the first seed's sequence table, window probabilities and the models' beliefs, one decision per test
    sequence. The tests of the motion hypothesis are ``pool_seeds``', which ``evaluate`` adds."""
    parts = parts_by_seed[next(iter(parts_by_seed))]
    ev = Evaluation({}, {}, {}, {}, {}, pd.concat([p.test_videos for p in parts], ignore_index=True))
    for task in parts[0].sequences:
        classes = TASK_CLASSES[task]
        seq = pd.concat([p.sequences[task] for p in parts], ignore_index=True)
        probs = {v: x for p in parts for v, x in p.probs[task].items()}
        curve = cp.accuracy_by_windows(
            [
                (p.probs[task][v], classes.index(actual))
                for seed_parts in parts_by_seed.values()
                for p in seed_parts
                for v, actual in zip(p.sequences[task].video_id, p.sequences[task].actual, strict=True)
            ]
        )
        curve.insert(1, "frames", curve["windows"] + cfg.window - 1)
        ev.window_probs[task], ev.sequences[task], ev.curves[task] = probs, seq, curve
    ev.summary, ev.fold_summaries, ev.baselines = summaries_over_seeds(parts_by_seed, cfg)
    ev.dynamics_frames = pd.concat([p.beliefs for p in parts], ignore_index=True)
    return ev


def motion_tests(parts: list[FoldOutcome], task: str, cfg: ContinuousConfig) -> dict[str, dict]:
    """``cp.motion_test`` of every dynamics model of ``task`` on the pooled sequences of ``parts`` (one seed's
    folds, or every seed's), the frame readout the control of the others where it ran."""
    garments = np.concatenate([cp.garments_of(p.sequences[task]) for p in parts])
    frame_ok = np.concatenate([p.frame_ma_ok[task] for p in parts])
    kinds = parts[0].motion[task]
    # the control (the frame readout: the motion model without its change inputs) is every other model's
    control = control_among(kinds)
    readout = np.concatenate([p.motion[task][control]["recorded"] for p in parts]) if control else None
    return {
        kind: cp.motion_test(
            {o: np.concatenate([p.motion[task][kind][o] for p in parts]) for o in ORDERS},
            frame_ok,
            np.concatenate([p.motion[task][kind]["early"] for p in parts]),
            cfg.n_boot,
            cfg.seed,
            clusters=garments,
            readout_ok=readout if kind != control else None,
        )
        for kind in kinds
    }


SEED_FIGURES = ("continuous_acc", "minus_frame_ma", "minus_shuffled", "minus_readout")


SEED_VERDICTS = ("beats_frame_ma", "reads_order", "beats_readout")


def pool_seeds(parts_by_seed: dict[int, list[FoldOutcome]], cfg: ContinuousConfig) -> dict[str, dict[str, dict]]:
    """The tests of the motion hypothesis over every training seed: per task and model ``cp.motion_test`` on the
    sequences of every seed's folds together (a garment's sequences of every seed resampled together, so the
    intervals are the seed-pooled paired intervals and the accuracy is the seed mean), with ``seeds``: each
    seed's own figures and verdicts, their mean and spread (sample std over seeds), and for each verdict
    whether it holds for every seed. A verdict the report states needs the seed-pooled interval above zero."""
    seeds = list(parts_by_seed)
    out: dict[str, dict[str, dict]] = {}
    for task in parts_by_seed[seeds[0]][0].sequences:
        pooled = motion_tests([p for s in seeds for p in parts_by_seed[s]], task, cfg)
        own = {s: motion_tests(parts_by_seed[s], task, cfg) for s in seeds}
        for kind, m in pooled.items():
            per_seed = {
                str(s): {k: own[s][kind][k] for k in (*SEED_FIGURES, *SEED_VERDICTS) if k in own[s][kind]}
                for s in seeds
            }
            spread = {}
            for k in SEED_FIGURES:
                values = [per_seed[str(s)][k] for s in seeds if k in per_seed[str(s)]]
                if values:
                    spread[f"{k}_mean"] = round(float(np.mean(values)), 4)
                    spread[f"{k}_std"] = round(float(np.std(values, ddof=1)), 4) if len(values) > 1 else 0.0
            every = {
                f"{k}_every_seed": all(per_seed[str(s)].get(k, False) for s in seeds) for k in SEED_VERDICTS if k in m
            }
            m["seeds"] = {"seeds": seeds, "per_seed": per_seed, **spread, **every}
        out[task] = pooled
    return out


def seed_ensembles(parts_by_seed: dict[int, list[FoldOutcome]], cfg: ContinuousConfig) -> dict[str, dict[str, dict]]:
    """Per task and model of step 4 the seed ensemble: every seed's probabilities averaged frame by frame (the
    paper's LSTM: window by window), then step 5's moving-average decision of every sequence, as each seed's
    model decides alone. Its accuracy on the pooled folds' sequences with the garment-level interval, beside
    the seed mean the tests report (it costs no training)."""
    seeds = list(parts_by_seed)
    out: dict[str, dict[str, dict]] = {}
    for task in parts_by_seed[seeds[0]][0].sequences:
        classes = TASK_CLASSES[task]
        columns = [f"p_{c}" for c in classes]
        kinds = list(parts_by_seed[seeds[0]][0].motion.get(task, {}))
        for kind in kinds:
            paper = get_model(kind).reference
            sequences = []
            for f, first in enumerate(parts_by_seed[seeds[0]]):
                if paper:
                    probs = {
                        v: np.mean([parts_by_seed[s][f].probs[task][v] for s in seeds], 0) for v in first.probs[task]
                    }
                else:
                    frames = pd.concat([parts_by_seed[s][f].beliefs for s in seeds], ignore_index=True)
                    frames = frames[(frames["model"] == kind) & (frames["task"] == task)]
                    mean = frames.groupby(["video_id", "frame_index"], sort=True)[columns].mean()
                    probs = {v: g.to_numpy() for v, g in mean.groupby(level="video_id", sort=True)}
                window = cfg.window if paper else 1
                test = first.test_videos[first.test_videos["video_id"].isin(list(probs))]
                sequences.append(cp.sequence_table(probs, test, task, classes, cfg.margin, cfg.patience, window))
            seq = pd.concat(sequences, ignore_index=True)
            ok = (seq["actual"] == seq["predicted"]).to_numpy(float)
            lo, hi = bootstrap_ci(ok, cfg.n_boot, seed=cfg.seed, clusters=cp.garments_of(seq))
            out.setdefault(task, {})[kind] = {
                "continuous_acc": round(float(ok.mean()), 4),
                "continuous_ci95": [round(lo, 4), round(hi, 4)],
                "seeds": seeds,
            }
    return out


def summaries_over_seeds(parts_by_seed: dict[int, list[FoldOutcome]], cfg: ContinuousConfig) -> tuple[dict, dict, dict]:
    """``pool_folds``' summary, each fold's summary and the baselines over every training seed of step 4: per task
    every seed's sequences of every fold together (tagged with their ``seed``), each paired with the same single
    frames (step 3's, which no step-4 seed changes). So every figure of the paper's LSTM is its seed mean, and
    its interval resamples garments with their sequences of every seed (as ``pool_seeds``' tests); the single
    frames' figures are those of one seed. Returns (task -> summary, task -> fold -> summary, task -> baselines)."""
    seeds = list(parts_by_seed)
    first = parts_by_seed[seeds[0]]
    summary, by_fold, sequences = {}, {}, {}
    for task in first[0].sequences:
        classes = TASK_CLASSES[task]
        tagged = [[p.sequences[task].assign(seed=s) for p in parts_by_seed[s]] for s in seeds]  # seed -> fold
        sequences[task] = pd.concat([fold for seed in tagged for fold in seed], ignore_index=True)
        single = pd.concat([p.single[task] for p in first], ignore_index=True)
        # "sequences": the test sequences (each decided once per seed)
        summary[task] = task_summary(sequences[task], single, classes, cfg) | {
            "sequences": sum(len(p.sequences[task]) for p in first),
            "seeds": seeds,
        }
        by_fold[task] = {
            str(p.fold): task_summary(
                pd.concat([seed[f] for seed in tagged], ignore_index=True), p.single[task], classes, cfg
            )
            | {"sequences": len(p.sequences[task])}
            for f, p in enumerate(first)
        }
    baselines = cp.baselines({p.fold: p.train_videos for p in first}, sequences, cfg.n_boot, cfg.seed)
    return summary, by_fold, baselines


def task_summary(seq: pd.DataFrame, single: pd.DataFrame, classes, cfg: ContinuousConfig) -> dict:
    """One task's figures on the sequences ``seq``: the single frames (``single``, step 3's test frames of the
    same videos), the continuous decision, their paired difference and the single frames' moving average."""
    single_cm = confusion_from_predictions(single, TASK_OF_CLASSES[tuple(classes)])
    return {
        "single_frame_acc": round(single_cm.accuracy(), 4),
        "single_frame_class_avg_acc": round(accuracy_row(single_cm)[-1] / 100, 4),
        **cp.summarise_task(seq, classes, cfg.n_boot, cfg.seed),
        **cp.paired_difference(seq, single, cfg.n_boot, cfg.seed),
        **cp.frame_moving_average(seq, single, classes, cfg.n_boot, cfg.seed),
    }
