"""Step 5's predictions on one fold's unseen garments: the frozen extractor and step 4's models over every
window of every test video (``cpdyn.dynamics.train``), fed as recorded, shuffled and reversed, beside the single
frames of step 3."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from cpdyn import continuous as cp
from cpdyn import stage_files as files
from cpdyn.config import ContinuousConfig
from cpdyn.dynamics import feature_cache
from cpdyn.dynamics import train as dy
from cpdyn.dynamics.motion import load_trained_models
from cpdyn.dynamics.registry import get_model, reference
from cpdyn.errors import ParamError
from cpdyn.labels import TASK_CLASSES
from cpdyn.run_spec import RunSpec
from cpdyn.training import pick_device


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
    from cpdyn.dynamics.motion import listed_models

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


ORDERS = ("recorded", "shuffled", "reversed")


TASK_OF_CLASSES = {tuple(c): t for t, c in TASK_CLASSES.items()}


def _fed_probabilities(kind, model, net, task, maps, cfg: ContinuousConfig, classify, order) -> np.ndarray:
    """A model's probabilities with a video's frames fed in ``order``, each row put back at the recorded time
    of the last frame it saw: a model that reads each frame (or window) alone then gives exactly its
    recorded-order rows, and only the use of the frames' order moves its decision."""
    import torch

    from cpdyn.dynamics.motion import frame_features, frame_probabilities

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
    from cpdyn.dynamics.frozen_head import frozen_classifier
    from cpdyn.dynamics.motion import time_orders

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
