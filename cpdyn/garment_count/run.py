"""The garment-count study's curve stage: every run of the curve trained and tested (``points.train_point``), the
accuracy on the fixed test garments against k for shape and weight, single frame and continuous, with the seed
spread and the garments' intervals, the fitted trends and the baselines, into the stage's tables and metrics."""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from tqdm.auto import tqdm

from cpdyn import config
from cpdyn import continuous as cp
from cpdyn.atomic import write_csv, write_json
from cpdyn.errors import ParamError
from cpdyn.garment_count.curve import CurveConfig, curve_runs, fit_log_trend, point_summary, study_split
from cpdyn.garment_count.params import load
from cpdyn.garment_count.points import default_recipe, outcome_matrix, run_name, run_split, train_point
from cpdyn.labels import TASK_CLASSES, TASK_COLUMN
from cpdyn.splits import garment_number, shape_garment_numbers
from cpdyn.tables import read_stage_table

MEASURES = {"frame_acc": "single frame", "continuous": "continuous"}  # outcome column -> the report's name
RUNS = "runs.csv"  # one row per run: k, seed, its training garments, validation accuracies, kept epochs, seconds
OUTCOMES = "outcomes.csv"  # one row per run, test video and task: frame_acc and continuous
SPLIT = "split.csv"  # the fixed test and validation garments, and the training pool


@dataclass(frozen=True, kw_only=True)
class CurvePaths:
    """The stage's files (the study's dvc.yaml names them; the notebook's parameters carry them)."""

    params_path: str | os.PathLike  # the study's params file (curve:)
    recipe_path: str | os.PathLike  # the default pipeline's params file (ablation:, lstm:: the recipe's terms)
    videos_csv: str | os.PathLike  # step 1's videos of the study
    segment_dir: str | os.PathLike  # step 2's frames of the study
    out_dir: str | os.PathLike  # the stage's tables (a DVC output)
    checkpoint_dir: str | os.PathLike  # one folder a run: its split and checkpoints (no DVC output: kept on a rerun)
    metrics_path: str | os.PathLike


@dataclass
class CurveOutputs:
    """What the stage wrote, for the notebook to show."""

    metrics: dict
    runs: pd.DataFrame
    outcomes: pd.DataFrame
    split: pd.DataFrame
    seconds: float


def plan(paths: CurvePaths, overrides: dict | None = None) -> tuple[CurveConfig, pd.DataFrame, object, list, object]:
    """The stage's config (``curve:`` with ``overrides``), the study's videos, its fixed split (from the data's
    garment numbers), its runs and the recipe: every check made before any training, each error naming its key."""
    cfg = load(paths.params_path, "curve", CurveConfig, overrides)
    recipe = default_recipe(
        cfg.extractor, cfg.dynamics, config.load("ablation", paths.recipe_path), config.load("lstm", paths.recipe_path)
    )
    videos = read_stage_table(paths.videos_csv, "import", ("video_id", "garment", "shape", "weight_class"))
    numbers = {s: sorted(n) for s, n in shape_garment_numbers(videos).items()}
    try:
        split = study_split(numbers, cfg.test_per_shape, cfg.val_per_shape, cfg.split_seed)
        runs = curve_runs(split, cfg.numbers("ks"), cfg.numbers("seeds"), cfg.subset_seed)
    except ValueError as err:
        raise ParamError(
            f"{paths.params_path}: curve.test_per_shape, val_per_shape and ks do not fit the study's garments "
            f"({', '.join(f'{len(n)} {s}' for s, n in numbers.items())}): {err}; lower them, or raise "
            "catalogue.per_shape"
        ) from None
    return cfg, videos, split, runs, recipe


def split_table(videos: pd.DataFrame, split) -> pd.DataFrame:
    """One row per garment of the study: its shape, weight class and role (test, val or pool)."""
    garments = videos.drop_duplicates("garment")[["garment", "shape", "weight_class"]]
    role = [split.role(s, garment_number(g)) for s, g in zip(garments["shape"], garments["garment"], strict=True)]
    return garments.assign(role=role).sort_values(["role", "shape", "garment"]).reset_index(drop=True)


def baselines(garments: pd.DataFrame, test_videos: pd.DataFrame) -> dict:
    """Per task the test sequences' accuracy of chance (one over the classes), of the majority class of the
    training pool's garments, and, for weight, of the shape prior (each shape's majority weight class over the
    pool's garments, applied to the test garments' true shape): what the curve must beat."""
    pool = garments[garments["role"] == "pool"]
    out = {}
    for task, classes in TASK_CLASSES.items():
        column = TASK_COLUMN[task]
        majority = cp.majority_class(pool[column])
        row = {
            "chance": round(1 / len(classes), 4),
            "majority": round(float((test_videos[column] == majority).mean()), 4),
        }
        if task == "weight":
            prior = cp.shape_prior_weights(pool)
            row["shape_prior"] = round(float((test_videos["shape"].map(prior) == test_videos[column]).mean()), 4)
        out[task] = row
    return out


def run_stage(paths: CurvePaths, overrides: dict | None = None, *, progress: bool = True) -> CurveOutputs:
    """Every run of the curve (resumed where its checkpoint is whole), then the stage's tables and metrics."""
    start = time.perf_counter()
    cfg, videos, split, runs, recipe = plan(paths, overrides)
    out = Path(paths.out_dir)
    garments = split_table(videos, split)
    write_csv(out / SPLIT, garments)
    outcomes, records = [], []
    for run in tqdm(runs, desc="garment-count runs", unit="run", disable=not progress):
        rows, record = train_point(
            run,
            run_split(videos, split, run),
            recipe,
            videos_csv=paths.videos_csv,
            segment_dir=paths.segment_dir,
            run_dir=Path(paths.checkpoint_dir) / run_name(run),
            progress=False,
        )
        outcomes.append(rows.assign(run=run_name(run), k=run.k, seed=run.seed))
        trained = ";".join(f"{s}:{'+'.join(map(str, n))}" for s, n in run.train.items())
        records.append({"run": run_name(run), **record, "train": trained})
    outcomes = pd.concat(outcomes, ignore_index=True)
    runs_table = pd.DataFrame(records)
    write_csv(out / OUTCOMES, outcomes)
    write_csv(out / RUNS, runs_table)
    test_videos = videos[videos["garment"].isin(garments.loc[garments["role"] == "test", "garment"])]
    metrics = summarise(outcomes, cfg) | {
        "baselines": baselines(garments, test_videos),
        "garments": {role: int((garments["role"] == role).sum()) for role in ("test", "val", "pool")},
        "test_sequences": int(len(test_videos)),
        "runs": int(len(runs_table)),
    }
    write_json(paths.metrics_path, metrics)
    return CurveOutputs(metrics, runs_table, outcomes, garments, time.perf_counter() - start)


def points_table(metrics: dict) -> pd.DataFrame:
    """Per task, measure and k: the runs' mean accuracy, their standard deviation and the test garments' 95 %
    interval (%), and the runs' own accuracies."""
    rows = []
    for task, measures in metrics["curve"].items():
        for measure, m in measures.items():
            for p in m["points"]:
                rows.append(
                    {
                        "task": task,
                        "measure": MEASURES[measure],
                        "k": p["k"],
                        "runs": p["runs"],
                        "mean (%)": round(100 * p["mean"], 1),
                        "seed sd": None if p["sd"] is None else round(100 * p["sd"], 1),
                        "95 % CI (garments)": f"[{100 * p['ci95'][0]:.0f}, {100 * p['ci95'][1]:.0f}]",
                        "runs (%)": ", ".join(f"{100 * v:.0f}" for v in p["by_run"]),
                    }
                )
    return pd.DataFrame(rows)


def answer_text(metrics: dict) -> str:
    """The study's answer per task and measure, in words: the garments a shape at which the trend reaches the
    target with its interval, or that the data cannot tell."""
    lines = []
    for task, measures in metrics["curve"].items():
        for measure, m in measures.items():
            t = m["trend"]
            lo, hi = (beyond_or(v, t["k_max"]) for v in t["k_target_ci95"])
            slope, s_lo, s_hi = (100 * np.log(2) * v + 0.0 for v in (t["b"], *t["b_ci95"]))  # + 0.0: no "-0.0"
            head = (
                f"- **{task}, {MEASURES[measure]}**: {slope:+.1f} points per doubling of the garments "
                f"(95 % CI {s_lo:+.1f} to {s_hi:+.1f})"
            )
            target = f"{100 * t['target']:.0f} %"
            at = beyond_or(t["k_target"], t["k_max"])
            if t["told"]:
                lines.append(f"{head}; the trend reaches {target} at **{at}** garments a shape (95 % CI {lo} to {hi}).")
            elif t["k_target"] is None:
                lines.append(
                    f"{head}; the fitted trend does not reach {target} within {t['k_max']:.0f} garments a shape, and "
                    f"**the data cannot tell** when it would (the resampled trends give {lo} to {hi})."
                )
            else:
                lines.append(
                    f"{head}; the fitted trend reaches {target} at {at} garments a shape, but **the data cannot "
                    f"tell**: the resampled trends give {lo} to {hi}."
                )
    return "\n".join(lines)


def summarise(outcomes: pd.DataFrame, cfg: CurveConfig) -> dict:
    """Per task and measure: each k's mean, seed spread and garments' interval (``point_summary``) and the fitted
    trend with its interval and the k reaching ``cfg.target`` (``fit_log_trend``, resampling runs and test
    garments)."""
    out = {}
    for task in TASK_CLASSES:
        own = outcomes[outcomes["task"] == task]
        if own.empty:
            continue
        k = own.drop_duplicates("run")["k"].to_numpy()
        out[task] = {}
        for measure in MEASURES:
            per_sequence, garments = outcome_matrix(own, measure)
            out[task][measure] = {
                "points": point_summary(k, per_sequence, garments, n_boot=cfg.n_boot, seed=cfg.split_seed),
                "trend": fit_log_trend(
                    k,
                    per_sequence,
                    garments=garments,
                    target=cfg.target,
                    n_boot=cfg.n_boot,
                    seed=cfg.split_seed,
                    k_max=cfg.k_max,
                ),
            }
    return {"curve": out}


def trend_rows(metrics: dict) -> pd.DataFrame:
    """The report's table of the fitted trends: per task and measure, the slope per doubling of garments and the
    garments a shape at which the trend reaches the target, each with its 95 % interval."""
    rows = []
    for task, measures in metrics["curve"].items():
        for measure, m in measures.items():
            t = m["trend"]
            lo, hi = (beyond_or(v, t["k_max"]) for v in t["k_target_ci95"])
            slope = [100 * b * np.log(2) for b in t["b_ci95"]]
            rows.append(
                {
                    "task": task,
                    "measure": MEASURES[measure],
                    "at k=1 (%)": round(100 * t["a"], 1),
                    "per doubling (points)": round(100 * t["b"] * np.log(2), 1) + 0.0,
                    "per doubling 95 % CI": f"[{slope[0] + 0.0:.1f}, {slope[1] + 0.0:.1f}]",
                    f"k at {100 * t['target']:.0f} %": beyond_or(t["k_target"], t["k_max"]),
                    "its 95 % CI": f"[{lo}, {hi}]",
                    "told": t["told"],
                }
            )
    return pd.DataFrame(rows)


def beyond_or(k: float | None, k_max: float) -> str:
    """Garments a shape as the report writes them: ``beyond k_max`` where the trend does not get there."""
    return f"beyond {k_max:.0f}" if k is None else f"{k:.0f}" if k >= 10 else f"{k:.1f}"


def readme_summary(metrics: dict) -> str:
    """The study's answer as the README states it, made from its committed metrics (``tests/test_readme.py``
    checks that the README holds exactly this text): per task, continuous accuracy at the smallest and largest k
    (the runs' mean, the test garments' interval), the slope per doubling and the garments a shape at the target."""
    parts = []
    for task, measures in metrics["curve"].items():
        m = measures["continuous"]
        first, last, t = m["points"][0], m["points"][-1], m["trend"]
        lo, hi = (beyond_or(v, t["k_max"]) for v in t["k_target_ci95"])
        at = beyond_or(t["k_target"], t["k_max"])
        reach = f"{100 * t['target']:.0f} % at {at} garments a shape [{lo}, {hi}]" + (
            "" if t["told"] else ": the data cannot tell"
        )
        parts.append(
            f"{task} {100 * first['mean']:.1f} % [{100 * first['ci95'][0]:.0f}, {100 * first['ci95'][1]:.0f}] at "
            f"k = {first['k']} and {100 * last['mean']:.1f} % [{100 * last['ci95'][0]:.0f}, "
            f"{100 * last['ci95'][1]:.0f}] at k = {last['k']}, {100 * t['b'] * np.log(2) + 0.0:+.1f} points per "
            f"doubling, {reach}"
        )
    base = metrics["baselines"]
    return (
        "Continuous accuracy (the GRU) on the unseen garments: "
        + "; ".join(parts)
        + f" (chance {100 * base['shape']['chance']:.0f} and {100 * base['weight']['chance']:.0f} %, weight from "
        f"the true shape {100 * base['weight']['shape_prior']:.0f} %)."
    )


def markdown_table(metrics: dict) -> str:
    """docs/study.md's table of the study's answer, made from its metrics (``tests/test_readme.py`` checks that the
    docs hold exactly this table): per task and measure each k's mean ± seed sd [test garments' 95 %], the slope per
    doubling of k and the k at the target, each with its 95 % interval."""
    first = next(iter(metrics["curve"].values()))["continuous"]
    ks = [p["k"] for p in first["points"]]
    target = f"{100 * first['trend']['target']:.0f} %"
    lines = [
        f"| k garments a shape | {' | '.join(map(str, ks))} | per doubling of k [95 %] | k at {target} [95 %] |",
        "| --- |" + " --- |" * (len(ks) + 2),
    ]
    for task, measures in metrics["curve"].items():
        for measure in ("continuous", "frame_acc"):
            m = measures[measure]
            t = m["trend"]
            cells = [
                f"{100 * p['mean']:.1f} ± {100 * (p['sd'] or 0):.1f} [{100 * p['ci95'][0]:.0f}, "
                f"{100 * p['ci95'][1]:.0f}]"
                for p in m["points"]
            ]
            slope, lo, hi = (100 * np.log(2) * v + 0.0 for v in (t["b"], *t["b_ci95"]))
            k_lo, k_hi = (beyond_or(v, t["k_max"]) for v in t["k_target_ci95"])
            at = beyond_or(t["k_target"], t["k_max"])
            reach = at if t["k_target"] is None else f"{at} [{k_lo}, {k_hi}]"
            name = f"{task}, {MEASURES[measure]}" + (" (GRU)" if measure == "continuous" else "")
            lines.append(f"| {name} | {' | '.join(cells)} | {slope:+.1f} [{lo:+.1f}, {hi:+.1f}] | {reach} |")
    return "\n".join(lines)
