"""The study report (``reports/index.html``, the last stage): what ran, with which params and revision.

Small readers over the pipeline's outputs; the summary notebook lays them out.
"""

from __future__ import annotations

import json
import os
import subprocess
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import yaml

from cpdyn import config
from cpdyn import model_registry as registry
from cpdyn import stage_files as files
from cpdyn.config import read_params
from cpdyn.labels import TASK_CLASSES
from cpdyn.metrics import ConfusionCounts, ci, pct

STAGE_REPORTS = {
    "import": "01_import",
    "segment": "02_segment",
    "ablation": "03_ablation",
    "lstm": "04_lstm",
    "continuous": "05_continuous",
}
STAGE_TITLES = {
    "import": "1 · capture import",
    "segment": "2 · segmentation",
    "ablation": "3 · backbone/modality ablation",
    "lstm": "4 · LSTM dynamics",
    "continuous": "5 · continuous evaluation",
}


def stage_timings(reports_dir: str | Path = "reports") -> pd.DataFrame:
    """Wall time of each stage's notebook, from the executed notebooks' papermill metadata."""
    rows = []
    for stage, name in STAGE_REPORTS.items():
        path = Path(reports_dir) / f"{name}.ipynb"
        if not path.is_file():
            continue
        meta = json.loads(path.read_text()).get("metadata", {}).get("papermill", {})
        rows.append(
            {
                "stage": STAGE_TITLES[stage],
                "notebook seconds": round(float(meta.get("duration") or 0.0), 1),
                "finished": str(meta.get("end_time", ""))[:19].replace("T", " "),
            }
        )
    table = pd.DataFrame(rows)
    if not table.empty:
        table.loc[len(table)] = {
            "stage": "total",
            "notebook seconds": round(table["notebook seconds"].sum(), 1),
            "finished": "",
        }
    return table


def _git(args: list[str], cwd: Path) -> str:
    try:
        return subprocess.run(["git", *args], cwd=cwd, capture_output=True, text=True, timeout=20).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return ""


def run_identity(repo: str | Path = ".") -> dict[str, str]:
    """The git commit (and whether the tree had changes), the DVC version and the lock file's
    record of each stage's outputs, at the time the report was made."""
    repo = Path(repo)
    commit = _git(["rev-parse", "--short", "HEAD"], repo) or "(not a git checkout)"
    dirty = _git(["status", "--porcelain", "--untracked-files=no"], repo)
    try:
        import dvc

        dvc_version = dvc.__version__
    except ImportError:  # pragma: no cover
        dvc_version = "?"
    lock = repo / "dvc.lock"
    outs = {}
    if lock.is_file():
        for stage, spec in (yaml.safe_load(lock.read_text()) or {}).get("stages", {}).items():
            outs[stage] = ", ".join(
                f"{o['path']} {str(o.get('md5', ''))[:8]}"
                for o in spec.get("outs", [])
                if str(o["path"]).startswith("build")
            )
    return {
        "git commit": commit + (" (with uncommitted changes)" if dirty else ""),
        "DVC": dvc_version,
        **{f"dvc.lock {s}": v for s, v in outs.items() if v},
    }


def run_machine(params_path: str | Path = "params.yaml") -> dict[str, str]:
    """What the networks ran on and in which precision (params.yaml's, the same on every machine): the figures
    of one precision differ from the other's."""
    import platform

    import torch

    cpu = platform.processor() or platform.machine()
    try:
        names = [
            ln.split(":", 1)[1].strip()
            for ln in Path("/proc/cpuinfo").read_text().splitlines()
            if ln.startswith("model name")
        ]
        cpu = names[0] if names else cpu
    except OSError:  # not Linux
        pass
    out = {"CPU": f"{cpu}, {os.cpu_count()} cores", "torch": torch.__version__}
    if torch.cuda.is_available():
        out["GPU"] = torch.cuda.get_device_name(0)
    for section in ("ablation", "lstm", "continuous"):
        out[f"precision, {section}"] = config.load(section, params_path).precision
    return out


def params_table(params_path: str | Path = "params.yaml") -> pd.DataFrame:
    """Every parameter of the run, one row per key, grouped by stage."""
    params = read_params(params_path)
    rows = [
        {"stage": section, "param": key, "value": json.dumps(value) if not isinstance(value, str) else value}
        for section, values in params.items()
        for key, value in (values or {}).items()
    ]
    return pd.DataFrame(rows).set_index(["stage", "param"])


def dataset_table(videos: pd.DataFrame, split: pd.DataFrame | None = None) -> pd.DataFrame:
    """One row per garment: shape, weight, class, drops and frames (and its role in the split)."""
    table = videos.groupby("garment", sort=True).agg(
        shape=("shape", "first"),
        grams=("grams", "first"),
        weight_class=("weight_class", "first"),
        drops=("video_id", "count"),
        frames=("frames", "sum"),
    )
    if split is not None:
        names = {"test": "test (unseen)", "val": "validation (held out)", "train": "train"}
        roles = split.groupby("garment")["split"].agg(lambda s: " / ".join(names.get(x, x) for x in sorted(set(s))))
        table["role (fold 1)"] = roles
    return table


def pct0(share: float) -> str:
    """A share as a whole percentage: 0.7 -> ``70``."""
    return f"{100 * share:.0f}"


def study_targets(ablation: dict, continuous: dict, targets) -> pd.DataFrame:
    """One row per target of the default study (``targets``: params.yaml ``report:``): what is required,
    what this run measured, whether it is met and by how many points it falls short. Read from the stages'
    metrics files."""
    val_shape = ablation.get("shape_val_acc", float("nan"))
    shape, weight = continuous.get("shape", {}), continuous.get("weight", {})
    wb = weight.get("baselines", {})
    rows = []

    def add(target, required, value, threshold, lower=None, lower_min=None):
        met = value >= threshold and (lower is None or lower > lower_min)
        short = max(threshold - value, 0.0) * 100
        measured = f"{100 * value:.1f}" + (f", lower bound {100 * lower:.0f}" if lower is not None else "")
        rows.append(
            {
                "target": target,
                "required": required,
                "measured (%)": measured,
                "met": "yes" if met else "no",
                "short by (points)": "" if met else f"{short:.1f}" if short else "lower bound",
            }
        )

    add(
        "shape, validation garments (held out of training, per frame)",
        f"≥ {pct0(targets.target_val_shape)} %",
        val_shape,
        targets.target_val_shape,
    )
    if shape:
        add(
            "shape, unseen garments (continuous)",
            f"≥ {pct0(targets.target_shape)} %, 95% CI lower bound > {pct0(targets.target_shape_lower)} %",
            shape["continuous_acc"],
            targets.target_shape,
            shape["continuous_ci95"][0],
            targets.target_shape_lower,
        )
    if weight:
        floor = max(wb.get("chance", 0.0), wb.get("majority_acc", 0.0))
        add(
            "weight, unseen garments (continuous)",
            f"≥ {pct0(targets.target_weight)} %, lower bound > chance and majority",
            weight["continuous_acc"],
            targets.target_weight,
            weight["continuous_ci95"][0],
            floor,
        )
    return pd.DataFrame(rows).set_index("target")


def dynamics_verdict(continuous: dict) -> str:
    """In words: does continuous perception (the LSTM's dynamics and the moving average) add anything to
    the single frame, and does its weight decision beat "weight follows the predicted shape"?"""
    parts = []
    for task in ("shape", "weight"):
        s = continuous.get(task)
        if not s or "continuous_minus_single" not in s:
            continue
        d, (lo, hi) = s["continuous_minus_single"], s["continuous_minus_single_ci95"]
        if lo > 0:
            how = "adds to the single frame"
        elif hi < 0:
            how = "is worse than the single frame"
        else:
            how = "is not distinguishable from the single frame"
        parts.append(
            f"For {task}, continuous perception {how} "
            f"({100 * d:+.1f} points, 95% CI [{100 * lo:+.0f}, {100 * hi:+.0f}])."
        )
        if "continuous_minus_frame_ma" in s:
            d, (lo, hi) = s["continuous_minus_frame_ma"], s["continuous_minus_frame_ma_ci95"]
            how = "better than" if lo > 0 else "worse than" if hi < 0 else "not distinguishable from"
            parts.append(
                f"Against the same moving average of the single-frame network's own probabilities (no LSTM: "
                f"{100 * s['frame_ma_acc']:.0f} %), the LSTM's decision is {how} it ({100 * d:+.1f} points, 95% CI "
                f"[{100 * lo:+.0f}, {100 * hi:+.0f}])"
                + (
                    ": the gain is the LSTM's."
                    if lo > 0
                    else ": the LSTM loses part of what averaging the single frames gets."
                    if hi < 0
                    else ": the LSTM's dynamics add nothing measurable here."
                )
            )
    w = continuous.get("weight", {})
    prior = w.get("baselines", {}).get("shape_prior_predicted_shape_acc")
    if prior is not None:
        lo = w["continuous_ci95"][0]
        beats = lo > prior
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


@dataclass(frozen=True)
class ReportPaths:
    """The report stage's folders (``dvc.yaml`` names them; the notebook's parameters carry them)."""

    build_dir: str | os.PathLike  # every stage's outputs (build/import, build/segment, ...)
    reports_dir: str | os.PathLike  # the metrics, the continuous summary, the plots' data, the stage reports


@dataclass
class Study:
    """What the study report shows, read from the stages' files (``run_stage``): nothing here is computed."""

    targets: config.ReportConfig
    videos: pd.DataFrame  # step 1's drops
    folds: list[int]  # the folds of the selected extractor and of steps 4-5
    split: pd.DataFrame  # the first fold's train / val / test drops
    segments: pd.DataFrame  # step 2's frames
    extractor_by_fold: pd.DataFrame  # step 3's class-average accuracy of the selected extractor per fold and task
    learning_curve: pd.DataFrame | None  # step 3's learning curve, None without one
    sequences: pd.DataFrame  # step 5's decisions, one row per test drop and task
    windows: pd.DataFrame  # step 5's LSTM windows
    phases: pd.DataFrame  # step 5's accuracy per phase of the drop (empty without ground truth)
    dynamics_phases: pd.DataFrame  # the same for step 4's models
    early_curves: dict[str, pd.DataFrame]  # step 5's accuracy against the frames seen, per task
    metrics: dict[str, dict]  # each stage's metrics file: import, segment, ablation, continuous, dynamics
    continuous: dict  # step 5's whole summary, baselines and intervals
    grid: dict  # step 3's whole grid (reports/ablation_grid.json): every cell, the choice and its terms


def run_stage(cfg: config.ReportConfig, paths: ReportPaths, *, progress=False) -> Study:
    """The report stage's inputs: every table and metrics file the study report lays out. The stages' tables
    and JSON files are read with the checked readers that name the stage to rerun when a file is cut; the
    learning curve (absent without one) and the early-decision curves are read as written. ``progress``:
    unused (nothing long runs here), for the stages' one shape."""
    from cpdyn.tables import SPLIT_COLUMNS, VIDEOS_COLUMNS, read_stage_table

    build, reports = Path(paths.build_dir), Path(paths.reports_dir)
    folds = files.read_folds(build / "ablation")
    curve = build / "ablation" / files.LEARNING_CURVE
    return Study(
        targets=cfg,
        videos=read_stage_table(build / "import" / files.VIDEOS, "import", VIDEOS_COLUMNS),
        folds=folds,
        split=read_stage_table(files.fold_dir(build / "ablation", folds[0]) / files.SPLIT, "ablation", SPLIT_COLUMNS),
        segments=read_stage_table(build / "segment" / files.SEGMENTS, "segment", ("video_id",)),
        extractor_by_fold=read_stage_table(
            build / "ablation" / files.EXTRACTOR_BY_FOLD, "ablation", ("task", "fold", "class_avg_acc")
        ),
        learning_curve=pd.read_csv(curve) if curve.is_file() else None,
        sequences=read_stage_table(build / "continuous" / files.SEQUENCES, "continuous", ("video_id", "task")),
        windows=read_stage_table(build / "continuous" / files.WINDOWS, "continuous", ("video_id", "task")),
        phases=read_stage_table(build / "continuous" / files.PHASE_ACCURACY, "continuous", ("phase", "accuracy")),
        dynamics_phases=read_stage_table(
            build / "continuous" / files.DYNAMICS_PHASE_ACCURACY, "continuous", ("phase", "accuracy")
        ),
        early_curves={
            t: pd.read_csv(files.early_decision_plot(reports / "plots" / "continuous", t)) for t in TASK_CLASSES
        },
        metrics={
            name: read_stage_json(reports / "metrics" / f"{name}.json", METRICS_STAGE[name])
            for name in ("import", "segment", "ablation", "continuous", "dynamics")
        },
        continuous=read_stage_json(reports / "continuous_summary.json", "continuous"),
        grid=read_stage_json(reports / "ablation_grid.json", "ablation"),
    )


# the stage that writes each metrics file (dynamics.json: step 5's tests of step 4's models)
METRICS_STAGE = {"import": "import", "segment": "segment", "ablation": "ablation", "continuous": "continuous"}
METRICS_STAGE["dynamics"] = "continuous"


def read_stage_json(path: str | Path, stage: str) -> dict:
    """A JSON object a stage wrote (metrics, the grid, step 5's summary), as a ``CpdynError`` naming the file and
    the stage to rerun when it is missing, cut or not an object."""
    from cpdyn.errors import CpdynError

    path = Path(path)
    rerun = f"run the {stage} stage again (dvc repro {stage})"
    if not path.is_file():
        raise CpdynError(f"{path} is missing: {rerun}")
    try:
        value = json.loads(path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise CpdynError(f"{path} is not the JSON the {stage} stage writes ({err}): {rerun}") from None
    if not isinstance(value, dict):
        raise CpdynError(f"{path} holds a {type(value).__name__}, not the object the {stage} stage writes: {rerun}")
    return value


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


def motion_verdict(dynamics: dict) -> str:
    """In words, from the intervals: does any model beat the single frames' moving average, does any read the
    order of the frames, and does one do both (the motion tells) for shape or weight? With the frame readout
    (the motion model without its change inputs) in the run, the motion tells only where such a model also
    beats that readout: otherwise its gain is a better-trained readout of single frames."""
    parts, told, readout_explains = [], [], []
    for task, models in dynamics.items():
        text, tells, explained = _task_motion_text(task, models)
        parts.append(text)
        told += [task] if tells else []
        readout_explains += [task] if explained else []
    if told:
        parts.append(
            f"**Verdict: the motion tells for {' and '.join(told)}**: a model that reads the order of the frames "
            "beats averaging single frames"
            + (
                " and the same model without its change inputs"
                if all(registry.control_among(dynamics[t]) for t in told)
                else ""
            )
            + ", with 95 % intervals above zero."
        )
    else:
        parts.append(_motion_missed(dynamics, readout_explains))
    return "\n\n".join(parts)


def _task_motion_text(task: str, models: dict) -> tuple[str, bool, bool]:
    """One task's sentence of the motion verdict, whether a model there shows the motion (beats averaging and
    reads order, and beats the frame readout when it ran), and whether the readout explains such a gain."""
    beat = [k for k, m in models.items() if m["beats_frame_ma"]]
    order = [k for k, m in models.items() if m["reads_order"]]
    both = [k for k in beat if k in order]
    unexplained = []
    control = registry.control_among(models)
    if control:
        # the readout sees no change between frames: it is the control, never the model that reads motion
        both = [k for k in both if k != control]
        unexplained = [k for k in both if not models[k].get("beats_readout", False)]
        both = [k for k in both if k not in unexplained]
    best = max(models, key=lambda k: models[k]["minus_frame_ma"])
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
    elif control and both:
        r = models[both[0]]
        text += (
            f" It also beats the frame readout (the same model with its change inputs at zero): "
            f"{_signed(r['minus_readout'], r['minus_readout_ci95'])} points."
        )
    return text, bool(both), bool(unexplained)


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


def study_table(continuous: dict) -> pd.DataFrame:
    """The study report's one table of step 5: single frame, continuous with its interval, the paired
    difference, the early stop and the baselines, per task (%)."""
    rows = []
    for t, s in continuous.items():
        b = s["baselines"]
        row = {
            "task": t,
            "single frame": pct(s["single_frame_acc"]),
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
    from cpdyn.labels import TASK_CLASSES

    columns = [f"p_{c}" for c in TASK_CLASSES[task]]
    rows = windows[windows.task == task].sort_values(["video_id", "window"])
    return {v: g[columns].to_numpy() for v, g in rows.groupby("video_id", sort=True)}


def continuous_confusions(sequences: pd.DataFrame) -> dict[str, object]:
    """Step 5's confusion matrix of each task (``sequences.csv``: task, actual, predicted), by title."""
    from cpdyn.labels import TASK_CLASSES

    return {
        f"continuous {t} (moving average), {int((sequences.task == t).sum())} sequences": ConfusionCounts(
            TASK_CLASSES[t]
        ).add(s.actual.tolist(), s.predicted.tolist())
        for t, s in sequences.groupby("task", sort=False)
    }


def traces_by_task(sequences: pd.DataFrame, windows: pd.DataFrame) -> tuple[dict, dict, int]:
    """From step 5's ``sequences.csv`` and ``windows.csv``: per task its sequences and its window
    probabilities per video, and the frame the first window ends at (``figures.ma_traces_by_task``)."""
    tasks = list(dict.fromkeys(sequences["task"]))
    return (
        {t: sequences[sequences.task == t] for t in tasks},
        {t: window_probabilities(windows, t) for t in tasks},
        int(windows["last_frame"].min()),
    )


FOLDS_COMMAND = "dvc exp run -S ablation.folds=all"  # the default; folds=1 is the paper's single split


def fold_caveat(folds: list[int]) -> str:
    """What the run's folds mean for its test figures. The recipe was chosen on each fold's validation
    garments (whole training garments held out, docs/study.md), never on a fold's test garments: every fold
    is an untouched test, and a pooled figure holds no choice's optimism."""
    text = (
        f"This run pools folds {', '.join(map(str, folds))}."
        if len(folds) > 1
        else f"This run trained fold {folds[0]} only; all four, pooled: `{FOLDS_COMMAND}`."
    )
    return text + (
        " The recipe was chosen on validation garments (one training garment of each shape held out in every "
        "fold), never on a fold's test garments: every fold's row is an untouched test."
    )


def fold_table(by_fold: pd.DataFrame) -> pd.DataFrame:
    """Step 3's class-average single-frame accuracy (%) of the selected extractor on the unseen garments of
    every fold (``extractor_by_fold.csv``: task, fold, class_avg_acc) for reading: one row per task, a column
    per fold, and ``mean ± std`` over the folds (std over folds, as step 3's tables) when there are several."""
    table = by_fold.pivot(index="task", columns="fold", values="class_avg_acc")
    values = table.to_numpy(dtype=float)  # the spread of the unrounded accuracies
    # formatted as every other accuracy of the report (correctly rounded: 38.15, stored as 38.1499..., is 38.1;
    # numpy's round gives 38.2, so that a fold would read 38.2 here and 38.1 in step 5's table beside it)
    table = table.rename(columns=lambda k: f"fold {k}").map(lambda v: f"{v:.1f}" if np.isfinite(v) else "")
    table.columns.name = None
    if table.shape[1] > 1:
        table["mean ± std"] = [f"{m:.1f} ± {sd:.1f}" for m, sd in zip(values.mean(1), values.std(1), strict=True)]
    return table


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


def grid_text(grid: dict) -> str:
    """What step 3's grid (``reports/ablation_grid.json``) shows, in words: the terms every cell trained on,
    each cell's class-average accuracy on the unseen garments with its garment-level interval against chance,
    and the extractor the validation garments chose."""
    terms, choice = grid["choice"]["grid"], grid["choice"]
    rates = terms.get("backbone_lr") or "none"
    lines = [
        f"Every cell trained on every {terms['frame_stride']}th frame of each training drop for {terms['epochs']} "
        f"epochs (lr {terms['lr']:g}; a backbone's own rate: `{rates}`, chosen with these terms on the validation "
        f"garments) and was tested on every {terms['test_stride']}th frame of the unseen garments."
    ]
    for task, classes in TASK_CLASSES.items():
        chance = 1 / len(classes)
        cells = {c: v[task] for c, v in grid["grid"].items() if task in v}
        above = [c for c, m in cells.items() if m["class_avg_ci95"][0] > chance]
        point = [c for c, m in cells.items() if m["class_avg_acc"] > chance and c not in above]
        best = max(cells, key=lambda c: cells[c]["class_avg_acc"])
        m = cells[best]
        lines.append(
            f"**{task.capitalize()}** (chance {100 * chance:.0f} %): best {best} {pct(m['class_avg_acc'])} % "
            f"{ci(m['class_avg_ci95'])}; interval above chance: {', '.join(above) or 'none'}"
            + (f"; above chance, interval reaching it: {', '.join(point)}" if point else "")
            + f"; at or below chance: {len(cells) - len(above) - len(point)} of {len(cells)} cells."
        )
    scores = ", ".join(f"{c} {v['val_cross_entropy']:.2f}" for c, v in choice["candidates"].items())
    lines.append(
        f"The extractor, chosen by the validation cross-entropy of the kept epoch (mean over tasks; {scores}): "
        f"**{grid['selected']}**, then trained on every fold for {choice['extractor']['epochs']} epochs on every "
        f"{choice['extractor']['frame_stride']}th frame."
    )
    return "\n\n".join(lines)


def paper_tables(ablation_dir: str | Path) -> list:
    """Step 3's Tables 1 (shape) and 2 (weight), this run's rows next to the paper's, each with its title:
    accuracies to a tenth, the validation cross-entropy to a hundredth, seconds whole."""
    tables = []
    for t, title in (("shape", "Table 1 · shape"), ("weight", "Table 2 · weight")):
        if not files.paper_table(ablation_dir, t).is_file():
            continue
        table = pd.read_csv(files.paper_table(ablation_dir, t)).set_index(["Feature extractor", "Source"])
        styled = table.style.set_caption(title).format(precision=1, na_rep="")
        for column, digits in (("val CE", "{:.2f}"), ("s", "{:.0f}")):
            if column in table.columns:
                styled = styled.format(digits, subset=[column], na_rep="")
        tables.append(styled)
    return tables
