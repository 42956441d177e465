"""Step 5's results for reading: its tables and sentences (step 5's notebook and the study report show them).
The verdicts are decided where the tests are computed (``cpdyn.evaluation.verdicts``); this module words them."""

from __future__ import annotations

import numpy as np
import pandas as pd

from cpdyn.dynamics import registry
from cpdyn.labels import TASK_CLASSES
from cpdyn.metrics import ConfusionCounts, ci, pct, small_sample_interval


def dynamics_verdict(continuous: dict, verdict: dict) -> str:
    """In words: does continuous perception (the LSTM's dynamics and the moving average) add anything to the
    single frame, and does its weight decision beat "weight follows the predicted shape"? ``continuous``: step 5's
    summary; ``verdict``: what step 5 decided (``verdicts.json``'s ``continuous``)."""
    parts = []
    for task in ("shape", "weight"):
        s, v = continuous.get(task), verdict.get(task, {})
        if not s or "vs_single" not in v:
            continue
        d, (lo, hi) = s["continuous_minus_single"], s["continuous_minus_single_ci95"]
        how = {
            "above": "adds to the single frame",
            "below": "is worse than the single frame",
            "neither": "is not distinguishable from the single frame",
        }[v["vs_single"]]
        parts.append(
            f"For {task}, continuous perception {how} "
            f"({100 * d:+.1f} points, 95% CI [{100 * lo:+.0f}, {100 * hi:+.0f}])."
        )
        if "vs_frame_ma" in v:
            d, (lo, hi) = s["continuous_minus_frame_ma"], s["continuous_minus_frame_ma_ci95"]
            side = v["vs_frame_ma"]
            how = {"above": "better than", "below": "worse than", "neither": "not distinguishable from"}[side]
            parts.append(
                f"Against the same moving average of the single-frame network's own probabilities (no LSTM: "
                f"{100 * s['frame_ma_acc']:.0f} %), the LSTM's decision is {how} it ({100 * d:+.1f} points, 95% CI "
                f"[{100 * lo:+.0f}, {100 * hi:+.0f}])"
                + {
                    "above": ": the gain is the LSTM's.",
                    "below": ": the LSTM loses part of what averaging the single frames gets.",
                    "neither": ": the LSTM's dynamics add nothing measurable here.",
                }[side]
            )
    w, wv = continuous.get("weight", {}), verdict.get("weight", {})
    if "beats_shape_prior" in wv:
        prior = w["baselines"]["shape_prior_predicted_shape_acc"]
        lo, beats = w["continuous_ci95"][0], wv["beats_shape_prior"]
        parts.append(
            f"The continuous weight decision ({100 * w['continuous_acc']:.0f} %, 95% CI from {100 * lo:.0f} %) "
            + ("beats" if beats else "does not beat")
            + f" the baseline that reads the weight off the predicted shape ({100 * prior:.0f} %): "
            + (
                "the dynamics add something beyond 'weight follows shape'."
                if beats
                else "in this run the dynamics add nothing beyond 'weight follows shape'."
            )
        )
    return " ".join(parts)


def _signed(d: float, bounds) -> str:
    return f"{100 * d:+.1f} [{100 * bounds[0]:+.0f}, {100 * bounds[1]:+.0f}]"


def motion_table(dynamics: dict) -> pd.DataFrame:
    """The tests of the motion hypothesis (``reports/metrics/dynamics.json``) for reading, points of accuracy
    with paired 95 % intervals: one row per task and model."""
    rows = []
    for task, models in dynamics.items():
        for kind in sorted(models, key=registry.order_key):
            m = models[kind]
            rows.append(
                {
                    "task": task,
                    "model": registry.title(kind),
                    "continuous (MA)": f"{pct(m['continuous_acc'])} {ci(m['continuous_ci95'])}",
                    "− single frames' MA": _signed(m["minus_frame_ma"], m["minus_frame_ma_ci95"]),
                    **(
                        {"− frame readout": _signed(m["minus_readout"], m["minus_readout_ci95"])}
                        if "minus_readout" in m
                        else {"− frame readout": ""}
                        if registry.is_control(kind)
                        else {}
                    ),
                    "shuffled": pct(m["shuffled_acc"]),
                    "lost when shuffled": _signed(m["minus_shuffled"], m["minus_shuffled_ci95"]),
                    "reversed": pct(m["reversed_acc"]),
                    "lost when reversed": _signed(m["minus_reversed"], m["minus_reversed_ci95"]),
                }
            )
    return pd.DataFrame(rows).set_index(["task", "model"])


def seed_table(dynamics: dict) -> pd.DataFrame:
    """Each dynamics model's figures per training seed (points): continuous accuracy, minus the single frames'
    moving average, lost when shuffled, minus the frame readout; their mean ± spread (std over seeds); and
    whether each verdict holds for every seed's own interval. Empty for a run of one seed."""
    rows = []
    for task, models in dynamics.items():
        for kind, m in models.items():
            seeds = m.get("seeds")
            if not seeds or len(seeds["seeds"]) < 2:
                continue
            row = {"task": task, "model": registry.title(kind)}
            for key, label in (
                ("continuous_acc", "continuous"),
                ("minus_frame_ma", "− frames' MA"),
                ("minus_shuffled", "lost shuffled"),
                ("minus_readout", "− readout"),
            ):
                if f"{key}_mean" not in seeds:
                    continue
                values = " / ".join(f"{100 * seeds['per_seed'][str(x)][key]:.1f}" for x in seeds["seeds"])
                row[f"{label}: per seed"] = values
                row[f"{label}: mean ± sd"] = f"{100 * seeds[f'{key}_mean']:.1f} ± {100 * seeds[f'{key}_std']:.1f}"
            row["every seed: beats MA / reads order"] = (
                f"{'yes' if seeds.get('beats_frame_ma_every_seed') else 'no'} / "
                f"{'yes' if seeds.get('reads_order_every_seed') else 'no'}"
            )
            rows.append(row)
    return pd.DataFrame(rows).fillna("").set_index(["task", "model"]) if rows else pd.DataFrame()


def seed_sentence(dynamics: dict) -> str:
    """How the figures and verdicts of the motion tests pool the training seeds, in one sentence."""
    seeds = next((m["seeds"]["seeds"] for models in dynamics.values() for m in models.values() if "seeds" in m), None)
    if not seeds or len(seeds) < 2:
        return "Every model trained with one seed: the intervals resample garments, not the training's randomness."
    return (
        f"Every model trained with {len(seeds)} seeds ({', '.join(map(str, seeds))}): each accuracy is the seed mean, "
        "each interval the seed-pooled paired interval (a garment's sequences of every seed resampled together), "
        "and a verdict is stated only where that interval lies above zero; the spread across seeds is below."
    )


def widened_claims(claims: list[tuple[str, float, list]], garments: int | None) -> str:
    """Which of a run's claims (each: its words, the difference and its 95 % interval, shares) still hold with every
    interval widened for the ``garments`` it resamples (``metrics.small_sample_interval``: the percentile
    bootstrap is too narrow on few garments), in words; "" without claims or garments."""
    if not claims or garments is None or garments < 2:
        return ""
    held, lost = [], []
    for claim, diff, bounds in claims:
        lo, hi = small_sample_interval(bounds, diff, garments)
        if lo > 0 or hi < 0:
            held.append(claim)
        else:
            lost.append(f"{claim} ({100 * diff:+.1f} {ci((lo, hi))})")
    factor = small_sample_interval((-1.0, 1.0), 0.0, garments)[1]
    text = (
        f"With every interval widened for the {garments} unseen garments (×{factor:.2f}, the small-sample correction)"
    )
    text += f", these claims still hold: {', '.join(held)}" if held else f", none of them holds: {', '.join(lost)}"
    if lost and held:
        text += f"; these no longer: {', '.join(lost)}"
    return text + "."


def pooled_garments(summary: dict) -> int | None:
    """The unseen garments step 5's pooled intervals resample (its summary, ``continuous_summary.json``)."""
    first = next(iter(summary.values()), {})
    return first.get("garments")


def motion_claims(task: str, models: dict, v: dict) -> list[tuple[str, float, list]]:
    """One task's claims of the motion verdict (``v``: ``verdicts.task_motion_verdict``) with their differences and
    intervals: a model beats the single frames' moving average, a model reads the frames' order."""
    return [
        (
            f"the {registry.title(k)} beats the frames' moving average ({task})",
            models[k]["minus_frame_ma"],
            models[k]["minus_frame_ma_ci95"],
        )
        for k in v["beats_frame_ma"]
    ] + [
        (
            f"the {registry.title(k)} reads the frames' order ({task})",
            models[k]["minus_shuffled"],
            models[k]["minus_shuffled_ci95"],
        )
        for k in v["reads_order"]
    ]


def motion_verdict(dynamics: dict, verdict: dict, garments: int | None = None) -> str:
    """The motion verdict in words: per task which models beat the single frames' moving average and which read
    the order of the frames, and whether one does both (the motion tells) for shape or weight. ``dynamics``: the
    tests (``reports/metrics/dynamics.json``); ``verdict``: what step 5 decided from their intervals
    (``verdicts.json``: ``motion``, ``motion_tells``). With the frame readout in the run, the motion tells only
    where such a model also beats that readout: otherwise its gain is a better-trained readout of single frames.
    With ``garments`` (the unseen garments the intervals resample: ``pooled_garments``), each claim is tested again
    with the intervals widened for so few (``widened_claims``)."""
    told, motion = verdict["motion_tells"], verdict["motion"]
    parts = [_task_motion_text(task, models, motion[task]) for task, models in dynamics.items()]
    if told:
        parts.append(
            f"**Verdict: the motion tells for {' and '.join(told)}**: a model that reads the order of the frames "
            "beats averaging single frames"
            + (" and the same model without its change inputs" if all(motion[t]["control"] for t in told) else "")
            + ", with 95 % intervals above zero."
        )
    else:
        explained = [t for t in dynamics if motion[t]["readout_explains"]]
        parts.append(_motion_missed(dynamics, explained))
    retest = widened_claims(
        [c for t, models in dynamics.items() for c in motion_claims(t, models, motion[t])], garments
    )
    return "\n\n".join(parts + ([retest] if retest else []))


def _task_motion_text(task: str, models: dict, v: dict) -> str:
    """One task's sentence of the motion verdict (``v``: its decided verdict, ``verdicts.task_motion_verdict``)."""
    beat, order, both, unexplained = v["beats_frame_ma"], v["reads_order"], v["shows_motion"], v["readout_explains"]
    best = v["best_against_frame_ma"]
    b = models[best]
    text = (
        f"**{task}**: "
        + (
            f"the {', '.join(registry.title(k) for k in beat)} beat{'s' if len(beat) == 1 else ''} the "
            "single frames' moving average"
            if beat
            else "no model beats the single frames' moving average"
        )
        + f" (the best, the {registry.title(best)}: {_signed(b['minus_frame_ma'], b['minus_frame_ma_ci95'])}"
        " points); "
        + (
            f"the {', '.join(registry.title(k) for k in order)} lose{'s' if len(order) == 1 else ''} "
            "accuracy when the frames are shuffled in time, so "
            + ("they read" if len(order) > 1 else "it reads")
            + " their order"
            if order
            else "no model loses accuracy measurably when the frames are shuffled in time"
        )
        + "."
    )
    if unexplained:
        r = models[unexplained[0]]
        text += (
            f" The frame readout (the same model with its change inputs at zero) explains that gain: the "
            f"{registry.title(unexplained[0])} against it "
            f"{_signed(r['minus_readout'], r['minus_readout_ci95'])} points."
        )
    elif v["control"] and both:
        r = models[both[0]]
        text += (
            f" It also beats the frame readout (the same model with its change inputs at zero): "
            f"{_signed(r['minus_readout'], r['minus_readout_ci95'])} points."
        )
    return text


def _motion_missed(dynamics: dict, readout_explains: list[str]) -> str:
    """The verdict where no task shows the motion: each task's highest lower bounds, and where the frame
    readout explains a model's gain."""
    short = []
    for task, models in dynamics.items():
        gain = max(models, key=lambda k: models[k]["minus_frame_ma_ci95"][0])
        # the frame readout loses nothing under shuffled time by construction: it never reads the order
        readers = [k for k in models if not registry.is_control(k)] or list(models)
        order = max(readers, key=lambda k: models[k]["minus_shuffled_ci95"][0])
        g, o = models[gain]["minus_frame_ma_ci95"][0], models[order]["minus_shuffled_ci95"][0]
        short.append(
            f"{task}: the highest lower bound against averaging is {100 * g:+.1f} points "
            f"({registry.title(gain)}), under shuffled time {100 * o:+.1f} ({registry.title(order)})"
        )
    explained = (
        f" For {' and '.join(readout_explains)} a model does both, but no better than the same model without its "
        "change inputs: the gain is the readout's, not the motion's."
        if readout_explains
        else ""
    )
    return (
        "**Verdict: not shown here; the target is missed.** No model both beats the single frames' moving average "
        "and loses accuracy under shuffled time with 95 % intervals above zero"
        + (" and beats the frame readout" if readout_explains else "")
        + " ("
        + "; ".join(short)
        + "; both must be above zero)."
        + explained
        + " Where in the drop each model reads the garment: the study report's phase "
        "figure of this section; what was tried: [docs/study.md](../docs/study.md#models-that-can-read-motion)."
    )


PAPER_CONTINUOUS = {"shape": ("47.6", "48"), "weight": ("48.3", "60")}  # single -> continuous, the paper's


def per_fold_table(continuous: dict) -> pd.DataFrame:
    """Step 5 on each fold's own unseen garments (%): garments and sequences, single frame, the single
    frames' moving average, continuous with its interval (resampling the fold's garments) and continuous
    minus the frames' moving average; one row per task and fold, and the pooled row the headline figures
    report. ``continuous``: ``reports/continuous_summary.json``."""
    rows = []
    for t, s in continuous.items():
        for fold, f in [*s.get("folds", {}).items(), ("pooled", s)]:
            rows.append(
                {
                    "task": t,
                    "fold": fold,
                    "garments": f.get("garments", ""),
                    "sequences": f["sequences"],
                    "single frame": pct(f["single_frame_acc"]),
                    "single frames, MA": pct(f["frame_ma_acc"]) if "frame_ma_acc" in f else "",
                    "continuous (MA)": pct(f["continuous_acc"]),
                    "95% CI": ci(f["continuous_ci95"]),
                    "continuous − frames' MA": (
                        f"{100 * f['continuous_minus_frame_ma']:+.1f}" if "continuous_minus_frame_ma" in f else ""
                    ),
                }
            )
    return pd.DataFrame(rows).set_index(["task", "fold"])


def choice_text(value) -> str:
    """A baseline's choice as text: a class, or per fold when the folds' training garments chose differently."""
    if isinstance(value, dict) and all(str(k).isdigit() for k in value):
        return "; ".join(f"fold {k}: {choice_text(v)}" for k, v in value.items())
    if isinstance(value, dict):
        return ", ".join(f"{k} → {v}" for k, v in value.items())
    return str(value)


def continuous_table(continuous: dict) -> pd.DataFrame:
    """Step 5's accuracies per task (%): single frame, per window, continuous with its interval, and the
    paper's single -> continuous. ``continuous``: the stage's metrics (``reports/metrics/continuous.json``)."""
    rows = []
    for t, s in continuous.items():
        rows.append(
            {
                "task": t,
                "single frame (frames)": pct(s["single_frame_acc"]),
                "single frame (class avg)": pct(s["single_frame_class_avg_acc"]),
                "per window": pct(s["window_acc"]),
                "continuous (MA)": pct(s["continuous_acc"]),
                "continuous 95% CI": ci(s["continuous_ci95"]),
                "continuous (class avg)": pct(s["continuous_class_avg_acc"]),
                "paper single → continuous": " → ".join(PAPER_CONTINUOUS[t]),
            }
        )
    return pd.DataFrame(rows).set_index("task")


def baselines_table(continuous: dict) -> pd.DataFrame:
    """Per task the baselines a classifier has to beat (chance, majority class and, for weight, the shape
    prior with the true and the predicted shape) next to this run's continuous accuracy (%)."""
    rows = []
    for t, s in continuous.items():
        b = s["baselines"]
        entries = [
            ("chance", b["chance"], None),
            (f"majority class ({choice_text(b['majority_class'])})", b["majority_acc"], b["majority_ci95"]),
        ]
        if t == "weight":
            entries.append(
                ("shape prior, true shape", b["shape_prior_true_shape_acc"], b["shape_prior_true_shape_ci95"])
            )
            if "shape_prior_predicted_shape_acc" in b:
                entries.append(
                    (
                        "shape prior, predicted shape",
                        b["shape_prior_predicted_shape_acc"],
                        b["shape_prior_predicted_shape_ci95"],
                    )
                )
        if "frame_ma_acc" in s:
            entries.append(("single frames, moving average (no LSTM)", s["frame_ma_acc"], s["frame_ma_ci95"]))
        entries.append(("this run: continuous (MA)", s["continuous_acc"], s["continuous_ci95"]))
        rows += [
            {"task": t, "baseline": name, "accuracy": pct(v), "95% CI": ci(c) if c is not None else ""}
            for name, v, c in entries
        ]
    return pd.DataFrame(rows).set_index(["task", "baseline"])


def early_stop_table(continuous: dict) -> pd.DataFrame:
    """Per task the early-stop rule's accuracy, its interval and the frames it used, against the whole sequence."""
    return pd.DataFrame(
        {
            t: {
                "early-stop accuracy": pct(s["early_acc"]),
                "95% CI": ci(s["early_ci95"]),
                "frames used (mean)": s["early_frames_mean"],
                "frames available (mean)": s["frames_mean"],
                "full-sequence accuracy": pct(s["continuous_acc"]),
            }
            for t, s in continuous.items()
        }
    )


def study_table(continuous: dict, noise: dict | None = None) -> pd.DataFrame:
    """The study report's one table of step 5: single frame (with the extractor's seed sd on step 3's first fold,
    from ``noise``: ``verdicts.noise_verdict``), continuous with its interval, the paired difference, the early
    stop and the baselines, per task (%)."""
    rows = []
    spread = (noise or {}).get("extractor_seed_sd", {})
    for t, s in continuous.items():
        b = s["baselines"]
        row = {
            "task": t,
            "single frame": pct(s["single_frame_acc"]),
            "single frame: extractor seed sd (fold 1)": pct(spread[t]) if t in spread else "",
            "single frames, MA (no LSTM)": (
                f"{pct(s['frame_ma_acc'])} {ci(s['frame_ma_ci95'])}" if "frame_ma_acc" in s else "n/a"
            ),
            "continuous (MA)": pct(s["continuous_acc"]),
            "95% CI": ci(s["continuous_ci95"]),
            "continuous − single-frame MA [95% CI]": (
                f"{100 * s['continuous_minus_frame_ma']:+.1f} {ci(s['continuous_minus_frame_ma_ci95'])}"
                if "continuous_minus_frame_ma" in s
                else "n/a"
            ),
            "continuous − single [95% CI]": (
                f"{100 * s['continuous_minus_single']:+.1f} {ci(s['continuous_minus_single_ci95'])}"
                if "continuous_minus_single" in s
                else "n/a"
            ),
            "early stop": f"{pct(s['early_acc'])} after {s['early_frames_mean']:.1f} of {s['frames_mean']:.0f} frames",
            "chance": pct(b["chance"]),
            "majority class": f"{pct(b['majority_acc'])} ({choice_text(b['majority_class'])})",
        }
        if t == "weight":
            row["shape prior (true shape)"] = pct(b["shape_prior_true_shape_acc"])
            row["shape prior (predicted shape)"] = pct(b.get("shape_prior_predicted_shape_acc", float("nan")))
        rows.append(row)
    return pd.DataFrame(rows).set_index("task").fillna("")


def window_probabilities(windows: pd.DataFrame, task: str) -> dict[str, np.ndarray]:
    """Step 5's ``windows.csv`` back as window probabilities per test video of ``task`` (windows in order)."""

    columns = [f"p_{c}" for c in TASK_CLASSES[task]]
    rows = windows[windows.task == task].sort_values(["video_id", "window"])
    return {v: g[columns].to_numpy() for v, g in rows.groupby("video_id", sort=True)}


def continuous_confusions(confusions: dict[str, dict]) -> dict[str, ConfusionCounts]:
    """Step 5's confusion matrix of each task by title (``confusions``: ``confusions.json``, what step 5 counted)."""
    return {
        f"continuous {t} (moving average), {int(np.sum(c['counts']))} sequences": ConfusionCounts(
            tuple(c["classes"]), np.asarray(c["counts"], dtype=np.int64)
        )
        for t, c in confusions.items()
    }


def traces_by_task(sequences: pd.DataFrame, windows: pd.DataFrame) -> tuple[dict, dict, int]:
    """From step 5's ``sequences.csv`` and ``windows.csv``: per task its sequences and its window
    probabilities per video, and the frame the first window ends at (``evaluation.figures.ma_traces_by_task``)."""
    tasks = list(dict.fromkeys(sequences["task"]))
    return (
        {t: sequences[sequences.task == t] for t in tasks},
        {t: window_probabilities(windows, t) for t in tasks},
        int(windows["last_frame"].min()),
    )


def phase_table(table: pd.DataFrame) -> pd.DataFrame:
    """``phase_accuracy`` for reading: one row per phase, a column per task and predictor, ``acc [lo, hi]``."""
    cells = table.assign(
        cell=[
            f"{a:.0f} [{lo:.0f}, {hi:.0f}]"
            for a, lo, hi in zip(table["accuracy"], table["ci_low"], table["ci_high"], strict=True)
        ]
    )
    wide = cells.pivot(index="phase", columns=["task", "predictor"], values="cell")
    order = list(dict.fromkeys(table["phase"]))
    tasks = list(dict.fromkeys(table["task"]))
    pairs = list(dict.fromkeys(zip(table["task"], table["predictor"], strict=True)))
    wide = wide.reindex(index=order, columns=sorted(pairs, key=lambda tp: tasks.index(tp[0])))  # tasks, then predictors
    frames = table.groupby("phase", sort=False)["frames"].max().reindex(order)
    wide.insert(0, ("", "frames"), frames.to_numpy())
    return wide


def phase_summary(table: pd.DataFrame) -> str:
    """``phase_accuracy`` in words: per task, the first predictor's best and worst phase, and whether
    each other predictor's interval lies above the first's anywhere (in the fall, the motion shows)."""
    lines = []
    for task, sub in table.groupby("task", sort=False):
        names = list(dict.fromkeys(sub["predictor"]))
        first = sub[sub["predictor"] == names[0]].set_index("phase")
        best, worst = first["accuracy"].idxmax(), first["accuracy"].idxmin()
        text = (
            f"**{task}**: {names[0]} reads it best in the **{best}** phase ({first.loc[best, 'accuracy']:.0f} %) "
            f"and worst in the **{worst}** phase ({first.loc[worst, 'accuracy']:.0f} %; chance "
            f"{first['chance'].iloc[0]:.0f} %)."
        )
        for other in names[1:]:
            o = sub[sub["predictor"] == other].set_index("phase")
            above = [p for p in o.index if p in first.index and o.loc[p, "ci_low"] > first.loc[p, "ci_high"]]
            fall = (
                f" (fall: {o.loc['fall', 'accuracy']:.0f} % against {first.loc['fall', 'accuracy']:.0f} %)"
                if "fall" in o.index and "fall" in first.index
                else ""
            )
            text += (
                f" The {other} is clearly better in: {', '.join(above)}."
                if above
                else f" The {other} is not clearly better in any phase{fall}."
            )
        lines.append(text)
    return "\n\n".join(lines)


TARGET_NAMES = {
    "val_shape": "shape, validation garments (held out of training, per frame)",
    "shape": "shape, unseen garments (continuous)",
    "weight": "weight, unseen garments (continuous)",
}


def _pct0(share: float) -> str:
    return f"{100 * share:.0f}"


def study_targets(targets: list[dict]) -> pd.DataFrame:
    """One row per target of the default study (``targets``: ``verdicts.json``'s, decided by step 5): what is
    required, what this run measured, whether it is met and by how many points it falls short."""
    rows = []
    for t in targets:
        required = f"≥ {_pct0(t['threshold'])} %"
        if t["target"] == "shape":
            required += f", 95% CI lower bound > {_pct0(t['lower_min'])} %"
        elif t["target"] == "weight":
            required += ", lower bound > chance and majority"
        short = max(t["threshold"] - t["value"], 0.0) * 100
        lower = t["lower"]
        rows.append(
            {
                "target": TARGET_NAMES[t["target"]],
                "required": required,
                "measured (%)": f"{100 * t['value']:.1f}"
                + (f", lower bound {100 * lower:.0f}" if lower is not None else ""),
                "met": "yes" if t["met"] else "no",
                "short by (points)": "" if t["met"] else f"{short:.1f}" if short else "lower bound",
            }
        )
    return pd.DataFrame(rows).set_index("target")


def seed_pooled(included: list[str]) -> str:
    """What step 5's intervals resample (``verdicts.noise_verdict``'s ``included``: the garments, then step 4's
    training seeds), in words: every garment is drawn with its sequences of every seed, so an interval is the seed
    mean's over garments, and the seeds' own spread is shown beside it, not resampled."""
    garments, *seeds = included
    if not seeds:
        return garments
    return (
        f"{garments}, each with its sequences of every one of {' and '.join(seeds)}: the interval of their seed mean, "
        "with the seeds' spread shown beside it, not resampled"
    )


def noise_sentence(noise: dict) -> str:
    """What step 5's intervals include (``verdicts.noise_verdict``), in words."""
    spread = noise.get("extractor_seed_sd", {})
    resampled = seed_pooled(noise["included"])
    text = f"Every interval of step 5 resamples {resampled}. It leaves out {noise['not_included']}."
    if spread:
        text += (
            " Another training run of the extractor moves the single-frame class average by a seed sd of "
            + ", ".join(f"{pct(v)} points ({t})" for t, v in spread.items())
            + " on step 3's first fold: a difference of that size between two runs of the study is noise."
        )
    return text


def seeds_sentence(continuous: dict) -> str:
    """Which of step 4's training seeds step 5's figures rest on (``continuous``: its summary), in words: the
    paper's LSTM's seed means (intervals over garments and seeds) in the tables, the verdicts, the targets and
    the accuracy by windows; the first seed's models in the confusion matrices, the traces and the phase table."""
    seeds = next(iter(continuous.values()), {}).get("seeds", [])
    if len(seeds) < 2:
        return ""
    return (
        f"The paper's LSTM's figures (continuous, early stop, their differences, the shape prior of its predicted "
        f"shape), the verdicts and the targets are its seed means over step 4's {len(seeds)} training seeds "
        f"({', '.join(map(str, seeds))}), as is the accuracy after each number of windows, each interval resampling "
        f"garments with their sequences of every seed; the confusion matrices, the traces and the accuracy in each "
        f"phase of the drop show the first seed's models ({seeds[0]}), one decision per test sequence."
    )
