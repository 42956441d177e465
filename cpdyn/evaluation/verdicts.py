"""Step 5's verdicts, decided where its tests are computed and written with its metrics
(``reports/metrics/verdicts.json``): whether the motion tells (per task, from the paired intervals of
``cpdyn.continuous.motion_test``), whether continuous perception adds to the single frame and beats the
shape prior, and whether the study's targets (``report:`` in params.yaml) are met. The tables and sentences
that word them are ``cpdyn.evaluation.tables``."""

from __future__ import annotations

from cpdyn.dynamics import registry


def _sign(bounds) -> str:
    """A paired difference's verdict from its 95 % interval: above, below, or not distinguishable from zero."""
    lo, hi = bounds
    return "above" if lo > 0 else "below" if hi < 0 else "neither"


def task_motion_verdict(models: dict) -> dict:
    """One task's verdict of the motion hypothesis (``models``: its models' ``motion_test``): the models that beat
    the single frames' moving average, those that read the frames' order (lose accuracy shuffled), those that do
    both and, where the frame readout (the control) ran, also beat it (``shows_motion``), those whose gain the
    readout explains; ``tells``: some model shows the motion."""
    beat = [k for k, m in models.items() if m["beats_frame_ma"]]
    order = [k for k, m in models.items() if m["reads_order"]]
    both = [k for k in beat if k in order]
    control = registry.control_among(models)
    explained = []
    if control:
        # the readout sees no change between frames: it is the control, never the model that reads motion
        both = [k for k in both if k != control]
        explained = [k for k in both if not models[k].get("beats_readout", False)]
        both = [k for k in both if k not in explained]
    return {
        "beats_frame_ma": beat,
        "reads_order": order,
        "shows_motion": both,
        "readout_explains": explained,
        "control": control,
        "best_against_frame_ma": max(models, key=lambda k: models[k]["minus_frame_ma"]),
        "tells": bool(both),
    }


def continuous_verdict(summary: dict) -> dict:
    """One task's verdicts of step 5's summary: continuous perception against the single frame and against the
    single frames' own moving average (``above``, ``below`` or ``neither``: the paired interval's side of zero),
    and for weight whether its interval's lower bound beats the shape prior (weight read off the predicted shape)."""
    out = {}
    if "continuous_minus_single_ci95" in summary:
        out["vs_single"] = _sign(summary["continuous_minus_single_ci95"])
    if "continuous_minus_frame_ma_ci95" in summary:
        out["vs_frame_ma"] = _sign(summary["continuous_minus_frame_ma_ci95"])
    prior = summary.get("baselines", {}).get("shape_prior_predicted_shape_acc")
    if prior is not None:
        out["beats_shape_prior"] = bool(summary["continuous_ci95"][0] > prior)
    return out


def target_verdicts(val_shape: float | None, summary: dict, targets) -> list[dict]:
    """One entry per target of the default study (``targets``: ``report:`` of params.yaml): the target, its
    threshold (and the interval's lower bound it needs), what this run measured, whether it is met.
    ``val_shape``: step 3's validation shape accuracy (its metrics' ``shape_val_acc``); ``summary``: step 5's."""
    rows = []

    def add(target, threshold, value, lower=None, lower_min=None):
        met = value >= threshold and (lower is None or lower > lower_min)
        rows.append(
            {"target": target, "threshold": threshold, "value": value, "lower": lower, "lower_min": lower_min}
            | {"met": bool(met)}
        )

    if val_shape is not None:  # None: step 3 ran no shape task
        add("val_shape", targets.target_val_shape, val_shape)
    shape, weight = summary.get("shape"), summary.get("weight")
    if shape:
        add(
            "shape",
            targets.target_shape,
            shape["continuous_acc"],
            shape["continuous_ci95"][0],
            targets.target_shape_lower,
        )
    if weight:
        wb = weight.get("baselines", {})
        floor = max(wb.get("chance", 0.0), wb.get("majority_acc", 0.0))
        add("weight", targets.target_weight, weight["continuous_acc"], weight["continuous_ci95"][0], floor)
    return rows


def motion_verdicts(dynamics: dict) -> dict:
    """The motion hypothesis over every task (``dynamics``: task -> model -> ``motion_test``): each task's
    ``task_motion_verdict`` and the tasks where the motion tells."""
    motion = {t: task_motion_verdict(models) for t, models in dynamics.items()}
    return {"motion": motion, "motion_tells": [t for t, v in motion.items() if v["tells"]]}


def verdicts(dynamics: dict, summary: dict, val_shape: float | None, targets) -> dict:
    """Every verdict of step 5 (``reports/metrics/verdicts.json``): per task the motion's and the continuous
    decision's, the tasks where the motion tells, and the study's targets."""
    return {
        **motion_verdicts(dynamics),
        "continuous": {t: continuous_verdict(s) for t, s in summary.items()},
        "targets": target_verdicts(val_shape, summary, targets),
    }


def noise_verdict(ablation_metrics: dict, lstm_seeds: int, tasks: list[str]) -> dict:
    """Which sources of noise step 5's intervals and verdicts include: the unseen garments (every interval is a
    cluster bootstrap over them) and, for step 4's models, their ``lstm_seeds`` training seeds (seed means,
    seed-pooled tests); not the extractor's training run, since steps 4 and 5 read its first seed. How far that
    one moves the single-frame class average is step 3's measurement on its first fold (``ablation_metrics``'
    ``{task}_test_class_avg_seed_sd``, a share; absent where step 3 trained one seed)."""
    return {
        "included": ["garments"] + ([f"step 4's training seeds ({lstm_seeds})"] if lstm_seeds else []),
        "not_included": "the extractor's training seed (steps 4 and 5 read its first seed)",
        "extractor_seed_sd": {
            t: ablation_metrics[f"{t}_test_class_avg_seed_sd"]
            for t in tasks
            if f"{t}_test_class_avg_seed_sd" in ablation_metrics
        },
    }
