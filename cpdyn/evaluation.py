"""Step 5's stage: continuous perception of the unseen garments' videos, its baselines and its files.

For every task step 3 selected an extractor for, the frozen extractor and step 4's LSTM give the
class probabilities of every window of every test video (``cpdyn.dynamics``); the moving-average
decisions, the early-stop rule, the bootstrap intervals and the baselines are ``cpdyn.continuous``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from cpdyn import continuous as cp
from cpdyn import dynamics as dy
from cpdyn import feature_cache
from cpdyn import stage_files as files
from cpdyn.atomic import write_csv, write_json
from cpdyn.config import ContinuousConfig
from cpdyn.errors import ParamError
from cpdyn.labels import TASK_CLASSES
from cpdyn.metrics import accuracy_row, confusion_from_predictions
from cpdyn.model_registry import control_among, get_model, reference
from cpdyn.motion import load_trained_models
from cpdyn.progress import bar
from cpdyn.run_spec import RunSpec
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
    dynamics: dict[str, dict[str, dict]] = field(default_factory=dict)  # task -> model -> motion_test
    dynamics_frames: pd.DataFrame = field(default_factory=pd.DataFrame)  # the models' beliefs frame by frame
    fold_summaries: dict[str, dict[str, dict]] = field(default_factory=dict)  # task -> fold -> its own summary

    def metrics(self) -> dict:
        """Per task the whole summary over the pooled folds with its baselines, and each fold's own summary
        (``reports/continuous_summary.json``)."""
        return {
            t: {**self.summary[t], "baselines": self.baselines[t], "folds": self.fold_summaries.get(t, {})}
            for t in self.summary
        }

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


def evaluate(
    cfg: ContinuousConfig, videos_csv, segment_dir, ablation_dir, lstm_dir, *, device: str, progress=True
) -> Evaluation:
    """Continuous perception of every test video of every fold step 3 trained the selected extractor on
    (each fold's own extractor and step 4's models of that fold, for every training seed step 4 ran), against
    the single-frame network. Every figure pools the folds' unseen garments, its intervals resampling
    garments; ``fold_summaries`` gives each fold's own. The sequence tables and summaries are the first
    seed's; the tests of the motion hypothesis (``dynamics``) pool every seed (``pool_seeds``)."""
    folds = files.read_folds(ablation_dir)
    frame_pred = read_stage_table(Path(ablation_dir) / files.TEST_PREDICTIONS, "ablation", ("video_id", "task"))
    by_fold = [
        evaluate_fold(
            cfg,
            fold,
            videos_csv=videos_csv,
            segment_dir=segment_dir,
            ablation_dir=files.fold_dir(ablation_dir, fold),
            lstm_dir=files.fold_dir(lstm_dir, fold),
            frame_pred=frame_pred,
            device=device,
        )
        for fold in bar(folds, progress, desc="folds", unit="fold")
    ]
    seeds = list(by_fold[0])
    ev = pool_folds([parts[seeds[0]] for parts in by_fold], cfg)
    ev.dynamics = pool_seeds({seed: [parts[seed] for parts in by_fold] for seed in seeds}, cfg)
    return ev


def check_lstm_window(lstm_state: dict, cfg: ContinuousConfig, path) -> None:
    """Step 5 reads the paper's LSTM over windows of ``continuous.window`` frames: those it was trained on
    (``lstm.window``, saved with it in ``path``), or a ``ParamError`` naming both."""
    trained = int(lstm_state["lstm"]["window"])
    if trained != cfg.window:
        raise ParamError(
            f"{path} was trained on windows of {trained} frames (lstm.window) but continuous.window is {cfg.window}: "
            "set both to the same number in params.yaml, then dvc repro"
        )


def trained_seeds(lstm_dir) -> list[int]:
    """The training seeds step 4 ran in a fold's folder (``models.json``; one, unnamed, for an older step 4)."""
    from cpdyn.motion import listed_models

    seeds = listed_models(lstm_dir).get("seeds")
    return [int(s) for s in seeds] if seeds else [0]


@dataclass
class FoldOutcome:
    """One fold's outcomes per task, before any statistic: window probabilities per test video, the sequence
    table (with its ``fold``), the single-frame network's test frames, and per dynamics model the 1/0 outcome
    of every sequence with the frames as recorded, shuffled and reversed."""

    fold: int
    probs: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)
    sequences: dict[str, pd.DataFrame] = field(default_factory=dict)
    single: dict[str, pd.DataFrame] = field(default_factory=dict)
    motion: dict[str, dict[str, dict]] = field(default_factory=dict)  # task -> model -> {order: ok, "early": ok}
    frame_ma_ok: dict[str, np.ndarray] = field(default_factory=dict)
    beliefs: pd.DataFrame = field(default_factory=pd.DataFrame)
    test_videos: pd.DataFrame = field(default_factory=pd.DataFrame)
    train_videos: pd.DataFrame = field(default_factory=pd.DataFrame)


def evaluate_fold(
    cfg: ContinuousConfig, fold: int, *, videos_csv, segment_dir, ablation_dir, lstm_dir, frame_pred, device
) -> dict[int, FoldOutcome]:
    """Training seed -> ``FoldOutcome`` of one fold: ``ablation_dir`` and ``lstm_dir`` are that fold's folders.
    The extractor's features are computed once and serve every seed's models."""
    extractors = feature_cache.load_extractors(ablation_dir)
    split_csv = Path(ablation_dir) / files.SPLIT
    seeds = trained_seeds(lstm_dir)
    outs = {seed: FoldOutcome(fold) for seed in seeds}
    target = pick_device(device)
    loaded = {}  # videos per extractor input (a joint network serves both tasks)
    for task, (net, state) in extractors.items():
        feature_cache.freeze(net.to(target))  # the Linear-only head folded, as in step 4 and the streaming predictor
        key = (net.modality, net.depth_input)
        if key not in loaded:
            loaded[key] = feature_cache.extractor_videos(net, videos_csv, segment_dir, split_csv)
        data = loaded[key]
        test = data.subset("test")
        dy.check_window(cfg.window, {"test": test}, "continuous.window", needed=0)
        classes = TASK_CLASSES[task]
        cache = feature_cache.cache_features(net, test, cfg.precision, progress=False)
        single = frame_pred[(frame_pred.run == RunSpec(**state["spec"]).name) & (frame_pred.task == task)]
        for seed, out in outs.items():
            folder = files.seed_dir(lstm_dir, seed, seeds[0])
            lstm_path = files.lstm_model(folder, task)
            lstm, lstm_state = dy.load_lstm(lstm_path)
            check_lstm_window(lstm_state, cfg, lstm_path)
            lstm.to(target)
            probs = dy.videos_window_probabilities(lstm, net, task, test, cfg.window, cfg.precision, cache)
            seq = cp.sequence_table(probs, test.videos, task, classes, cfg.margin, cfg.patience, cfg.window)
            out.probs[task], out.sequences[task], out.single[task] = probs, seq.assign(fold=fold), single
            models = {reference().name: lstm, **load_trained_models(lstm_dir, task, folder)}
            out.motion[task], out.frame_ma_ok[task], beliefs = dynamics_outcomes(
                task, models, net, test, cache, probs, single, cfg
            )
            out.beliefs = pd.concat([out.beliefs, beliefs.assign(fold=fold)], ignore_index=True)
            out.test_videos = test.videos.assign(fold=fold)
            out.train_videos = data.videos[data.videos.split == "train"]
    return outs


def pool_folds(parts: list[FoldOutcome], cfg: ContinuousConfig) -> Evaluation:
    """Every statistic of step 5 over the pooled test sequences of ``parts`` (each fold's unseen garments),
    its intervals resampling garments, and each fold's own summary (``Evaluation.fold_summaries``); the tests
    of the motion hypothesis are ``pool_seeds``' (every seed's parts), which ``evaluate`` adds."""
    ev = Evaluation({}, {}, {}, {}, {}, pd.concat([p.test_videos for p in parts], ignore_index=True))
    for task in parts[0].sequences:
        classes = TASK_CLASSES[task]
        seq = pd.concat([p.sequences[task] for p in parts], ignore_index=True)
        single = pd.concat([p.single[task] for p in parts], ignore_index=True)
        probs = {v: x for p in parts for v, x in p.probs[task].items()}
        labels = dict(zip(seq.video_id, seq.actual))
        curve = cp.accuracy_by_windows([(probs[v], classes.index(labels[v])) for v in seq.video_id])
        curve.insert(1, "frames", curve["windows"] + cfg.window - 1)
        ev.window_probs[task], ev.sequences[task], ev.curves[task] = probs, seq, curve
        ev.summary[task] = task_summary(seq, single, classes, cfg)
        ev.fold_summaries[task] = {
            str(p.fold): task_summary(p.sequences[task], p.single[task], classes, cfg) for p in parts
        }
    ev.dynamics_frames = pd.concat([p.beliefs for p in parts], ignore_index=True)
    ev.baselines = cp.baselines({p.fold: p.train_videos for p in parts}, ev.sequences, cfg.n_boot, cfg.seed)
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


ORDERS = ("recorded", "shuffled", "reversed")
TASK_OF_CLASSES = {tuple(c): t for t, c in TASK_CLASSES.items()}


def _fed_probabilities(kind, model, net, task, maps, cfg: ContinuousConfig, classify, order) -> np.ndarray:
    """A model's probabilities with a video's frames fed in ``order``, each row put back at the recorded time
    of the last frame it saw: a model that reads each frame (or window) alone then gives exactly its
    recorded-order rows, and only the use of the frames' order moves its decision."""
    import torch

    from cpdyn.motion import frame_features, frame_probabilities

    if get_model(kind).reference:
        fed = maps[torch.as_tensor(order)].contiguous(memory_format=torch.channels_last)
        rows = dy.window_probabilities(model, net, task, fed, cfg.window, cfg.precision, classify)
        return rows[np.argsort(order[cfg.window - 1 :], kind="stable")]
    rows = frame_probabilities(model, frame_features(maps), order)
    return rows[np.argsort(order, kind="stable")]


def dynamics_outcomes(task, models: dict, net, test, cache, paper_probs, single, cfg: ContinuousConfig):
    """Step 5's tests of the motion hypothesis for ``task``, before any statistic: every model (the paper's
    LSTM and step 4's sequence and motion models) through the same moving-average decision with the frames as
    recorded, shuffled and reversed. Returns (model -> {order: 1/0 per sequence, "early": 1/0 per sequence},
    the single frames' moving average 1/0 per sequence, one row per model, test video and frame of the models'
    recorded-order beliefs)."""
    from cpdyn.models import frozen_classifier
    from cpdyn.motion import time_orders

    classes = TASK_CLASSES[task]
    frame_ok = None
    outcomes, rows = {}, []
    ids = list(test.videos["video_id"])
    classify = frozen_classifier(net, task, tuple(next(iter(cache.values())).shape[1:])) if cache else None
    for kind, model in models.items():
        paper = get_model(kind).reference
        window = cfg.window if paper else 1
        ok = {}
        for order_name in ORDERS:
            probs = {}
            for i, v in enumerate(ids):
                if paper and order_name == "recorded":
                    probs[v] = paper_probs[v]  # step 5's own numbers, as computed above
                    continue
                order = time_orders(len(cache[v]), cfg.seed, i)[order_name]
                probs[v] = _fed_probabilities(kind, model, net, task, cache[v], cfg, classify, order)
            seq = cp.sequence_table(probs, test.videos, task, classes, cfg.margin, cfg.patience, window)
            ok[order_name] = (seq["actual"] == seq["predicted"]).to_numpy(float)
            if order_name == "recorded":
                frame_ok = cp.frame_ma_correct(seq, single, classes) if frame_ok is None else frame_ok
                ok["early"] = (seq["actual"] == seq["early_predicted"]).to_numpy(float)
                if not paper:
                    rows += _belief_rows(kind, task, probs, seq, classes)
        outcomes[kind] = ok
    return outcomes, frame_ok, pd.DataFrame(rows)


def _belief_rows(kind, task, probs, seq, classes) -> list[dict]:
    actual = dict(zip(seq["video_id"], seq["actual"], strict=True))
    return [
        {
            "model": kind,
            "task": task,
            "video_id": v,
            "frame_index": t,
            "actual": actual[v],
            "predicted": classes[int(np.argmax(row))],
            **{f"p_{c}": round(float(x), 6) for c, x in zip(classes, row)},
        }
        for v, p in probs.items()
        if v in actual
        for t, row in enumerate(p)
    ]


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
    """``windows.csv``, ``sequences.csv`` and the dynamics models' beliefs ``dynamics_frames.csv`` (``out_dir``),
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
    write_json(summary_path, ev.metrics())
    write_json(metrics_path, ev.headline_metrics())
    write_json(dynamics_path, ev.dynamics)


@dataclass(frozen=True)
class ContinuousPaths:
    """The stage's folders and files (``dvc.yaml`` names them; the notebook's parameters carry them)."""

    videos_csv: str | os.PathLike  # step 1's video table
    manifest_csv: str | os.PathLike  # step 1's frame table: the phase of the drop of each simulated frame
    segment_dir: str | os.PathLike  # step 2's segmented videos
    ablation_dir: str | os.PathLike  # step 3's folds: extractors, splits, single-frame test predictions
    lstm_dir: str | os.PathLike  # step 4's models of every fold and seed
    out_dir: str | os.PathLike  # windows, sequences, the models' beliefs, the per-phase tables
    plots_dir: str | os.PathLike  # confusion and early-decision plots for dvc plots
    metrics_path: str | os.PathLike  # the headline numbers (dvc metrics show)
    summary_path: str | os.PathLike  # every number of the evaluation, baselines and intervals
    dynamics_path: str | os.PathLike  # the tests of the motion hypothesis, per task and model


def run_stage(cfg: ContinuousConfig, paths: ContinuousPaths, *, device: str, progress=True) -> Evaluation:
    """Step 5: ``evaluate`` every test video of step 3's split, ``write_outputs``, and the accuracy in each
    phase of the drop (``write_phase_tables``)."""
    p = paths
    ev = evaluate(cfg, p.videos_csv, p.segment_dir, p.ablation_dir, p.lstm_dir, device=device, progress=progress)
    write_outputs(ev, cfg.window, p.out_dir, p.plots_dir, p.metrics_path, p.summary_path, p.dynamics_path)
    write_phase_tables(cfg, p.manifest_csv, p.ablation_dir, p.out_dir)
    return ev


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
