"""The study report (``reports/index.html``, the last stage): it reads every stage's files through the checked
readers (``run_stage``) and formats them; each step's own tables, verdicts and figures come from that step
(``cpdyn.ablation``, ``cpdyn.evaluation``), what ran and where from ``cpdyn.report.provenance``. Nothing is computed
here."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from cpdyn import config
from cpdyn import stage_files as files
from cpdyn.evaluation.tables import widened_claims
from cpdyn.labels import TASK_CLASSES
from cpdyn.metrics import ci, pct
from cpdyn.stage_files import read_stage_json
from cpdyn.tables import read_stage_table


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


@dataclass(frozen=True, kw_only=True)
class ReportPaths:
    """The report stage's folders (``dvc.yaml`` names them; the notebook's parameters carry them)."""

    build_dir: str | os.PathLike  # every stage's outputs (build/import, build/segment, ...)
    reports_dir: str | os.PathLike  # the metrics, the continuous summary, the plots' data, the stage reports


@dataclass
class Study:
    """What the study report shows, read from the stages' files (``run_stage``): nothing here is computed."""

    targets: config.ReportConfig  # the study's targets (``report:``), which step 5 decided (``verdicts``)
    iou_target: float  # step 2's target IoU (``segment.iou_target``)
    videos: pd.DataFrame  # step 1's drops
    folds: list[int]  # the folds of the selected extractor and of steps 4-5
    split: pd.DataFrame  # the first fold's train / val / test drops
    segments: pd.DataFrame  # step 2's frames
    extractor_by_fold: pd.DataFrame  # step 3's class-average accuracy of the selected extractor per fold and task
    learning_curve: pd.DataFrame | None  # step 3's learning curve, None without one
    sequences: pd.DataFrame  # step 5's decisions, one row per test drop and task
    windows: pd.DataFrame  # step 5's LSTM windows
    confusions: dict  # step 5's confusion counts per task
    phases: pd.DataFrame  # step 5's accuracy per phase of the drop (empty without ground truth)
    dynamics_phases: pd.DataFrame  # the same for step 4's models
    early_curves: dict[str, pd.DataFrame]  # step 5's accuracy against the frames seen, per task
    metrics: dict[str, dict]  # each stage's metrics file: import, segment, ablation, continuous, dynamics, verdicts
    continuous: dict  # step 5's whole summary, baselines and intervals
    grid: dict  # step 3's whole grid (reports/ablation_grid.json): every cell, the choice and its terms

    @property
    def verdicts(self) -> dict:
        """Step 5's verdicts (``reports/metrics/verdicts.json``): the motion's, the continuous decision's and
        the targets'."""
        return self.metrics["verdicts"]


# the stage that writes each metrics file (dynamics.json and verdicts.json: step 5's, of step 4's models too)
METRICS_STAGE = {"import": "import", "segment": "segment", "ablation": "ablation", "continuous": "continuous"}
METRICS_STAGE |= {"dynamics": "continuous", "verdicts": "continuous"}


def run_stage(cfg: config.ReportConfig, paths: ReportPaths, *, iou_target: float) -> Study:
    """The report stage's inputs: every table and metrics file the study report lays out, each read with the
    checked readers that name the stage to rerun when a file is missing or cut (the learning curve is optional:
    absent without one). ``cfg``: the study's targets; ``iou_target``: step 2's. Nothing long runs here, so
    it shows no progress."""
    from cpdyn.tables import SPLIT_COLUMNS, VIDEOS_COLUMNS

    build, reports = Path(paths.build_dir), Path(paths.reports_dir)
    folds = files.read_folds(build / "ablation")
    curve = build / "ablation" / files.LEARNING_CURVE
    cont = build / "continuous"
    continuous = read_stage_json(reports / "continuous_summary.json", "continuous")
    return Study(
        targets=cfg,
        iou_target=iou_target,
        videos=read_stage_table(build / "import" / files.VIDEOS, "import", VIDEOS_COLUMNS),
        folds=folds,
        split=read_stage_table(files.fold_dir(build / "ablation", folds[0]) / files.SPLIT, "ablation", SPLIT_COLUMNS),
        segments=read_stage_table(build / "segment" / files.SEGMENTS, "segment", ("video_id",)),
        extractor_by_fold=read_stage_table(
            build / "ablation" / files.EXTRACTOR_BY_FOLD, "ablation", ("task", "fold", "class_avg_acc")
        ),
        learning_curve=read_stage_table(curve, "ablation", ("task", "train_drops")) if curve.is_file() else None,
        sequences=read_stage_table(cont / files.SEQUENCES, "continuous", ("video_id", "task")),
        windows=read_stage_table(cont / files.WINDOWS, "continuous", ("video_id", "task")),
        confusions=read_stage_json(cont / files.CONFUSIONS, "continuous"),
        phases=read_stage_table(cont / files.PHASE_ACCURACY, "continuous", ("phase", "accuracy")),
        dynamics_phases=read_stage_table(cont / files.DYNAMICS_PHASE_ACCURACY, "continuous", ("phase", "accuracy")),
        early_curves={
            t: read_stage_table(
                files.early_decision_plot(reports / "plots" / "continuous", t), "continuous", ("frames", "accuracy")
            )
            for t in continuous
        },
        metrics={
            name: read_stage_json(reports / "metrics" / f"{name}.json", stage) for name, stage in METRICS_STAGE.items()
        },
        continuous=continuous,
        grid=read_stage_json(reports / "ablation_grid.json", "ablation"),
    )


def frames_per_second(videos: pd.DataFrame) -> float:
    """The recording's frame rate over every drop (step 1's ``videos.csv``: frames, duration_s); NaN without
    durations."""
    seconds = videos["duration_s"].sum()
    return float(videos["frames"].sum() / seconds) if seconds else float("nan")


def drops_by_class(videos: pd.DataFrame) -> pd.DataFrame:
    """Step 1's drops counted per shape and weight class."""
    return (
        pd.crosstab(videos["shape"], videos["weight_class"])
        .reindex(columns=["light", "medium", "heavy"], fill_value=0)
        .rename_axis(index="shape", columns="drops per weight class")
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


def seed_cell_text(m: dict) -> str:
    """A cell's seed mean ± seed sd with its interval over garments and seeds: ``38.2 ± 2.1 [25, 55]``."""
    return f"{pct(m['class_avg_acc'])} ± {pct(m['class_avg_acc_sd'])} {ci(m['class_avg_ci95'])}"


def first_fold_garments(grid: dict) -> int | None:
    """The unseen garments of the grid's fold (one of every shape: fold k holds garment k of each), which its
    intervals resample; None where the grid does not record the data set."""
    shapes = grid.get("data", {}).get("garments")
    return len(shapes) if shapes else None


def point_interval_text(grid: dict) -> str:
    """A sentence on the grid's intervals that read as one value (``[0, 0]``), or "" where there is none: such an
    interval shows that the bootstrap had no spread to draw on the few unseen garments, not that the cell is surely
    there."""
    keys = ("class_avg_ci95", "ensemble_ci95")  # a grid of one seed has no ensemble
    bounds = [m[k] for v in grid["grid"].values() for m in v.values() for k in keys if k in m]
    points = sorted({ci(b) for b in bounds if ci((b[0], b[0])) == ci(b)})  # both ends print alike
    if not points:
        return ""
    n = first_fold_garments(grid)
    garments = f"the {n} unseen garments" if n else "the unseen garments"
    return (
        f"An interval of one value ({', '.join(points)}) belongs to a cell whose resamples all gave about the same "
        f"figure: a cell that gets nearly every one of {garments} wrong (or right) with every seed leaves the "
        "bootstrap no spread to draw. It does not mean the cell is surely there."
    )


def comparison_sentence(task: str, decided: dict, cells: dict, garments: int | None = None) -> str:
    """Step 3's paired comparisons of one task (``decided``: ``ablation.outputs.grid_comparisons``) in words:
    "A beats B" only where the paired difference's interval excludes zero; the other pairs this run cannot
    tell apart. With ``garments`` (the unseen garments the intervals resample), which of those claims still hold
    with every interval widened by the small-sample correction (``metrics.small_sample_interval``)."""
    leader = decided["leader"]
    beaten = [d["b"] for d in decided["leader_vs_others"] if d["verdict"] == leader]
    tied = [d for d in decided["leader_vs_others"] if d["verdict"] == "tie"]
    text = f"highest seed mean: {leader} {seed_cell_text(cells[leader])}; "
    text += f"it beats {', '.join(beaten)}" if beaten else "it beats no other cell"
    if tied:
        gaps = ", ".join(f"{d['b']} ({100 * d['diff']:+.1f} {ci(d['ci95'])})" for d in tied)
        text += f"; this run cannot tell it from {gaps}"
    modality = []
    for d in decided["depth_vs_rgb"]:
        backbone = d["a"].rpartition("-")[0]
        if d["verdict"] == "tie":
            modality.append(f"{backbone}: cannot tell ({100 * d['diff']:+.1f} {ci(d['ci95'])})")
        else:
            modality.append(f"{backbone}: {d['verdict'].rpartition('-')[2]} ({100 * d['diff']:+.1f} {ci(d['ci95'])})")
    if modality:
        text += ". Depth against RGB, " + "; ".join(modality)
    claims = [
        (f"{d['verdict']} over {d['b'] if d['verdict'] == d['a'] else d['a']}", d["diff"], d["ci95"])
        for d in {(d["a"], d["b"]): d for d in decided["leader_vs_others"] + decided["depth_vs_rgb"]}.values()
        if d["verdict"] != "tie"
    ]  # a pair decided twice (the leader's and the modality's) is one claim
    retest = widened_claims(claims, garments)
    return f"{text}. {retest}" if retest else f"{text}."


def present_classes(grid: dict, task: str) -> list[str]:
    """The classes of ``task`` the data set has (step 3's ``data`` record; all of them in a run without it)."""
    return grid.get("data", {}).get("classes_present", {}).get(task) or list(TASK_CLASSES[task])


def data_text(grid: dict) -> str:
    """The data set's folds in words: the folds, the garments no fold tests, the classes the data lacks."""
    data = grid.get("data", {})
    counts = data.get("garments", {})
    text = (
        f"Folds {', '.join(map(str, grid['folds']))}: each holds garment k of every shape out "
        f"({', '.join(f'{s} {n}' for s, n in counts.items())} garments)."
    )
    if data.get("untested_garments"):
        text += (
            f" Not every shape has a garment of every number, so {', '.join(data['untested_garments'])} "
            "train in every fold and are never tested."
        )
    absent = {t: c for t, c in data.get("classes_absent", {}).items() if c}
    if absent:
        text += (
            " The data has no "
            + "; ".join(f"{t} {', '.join(c)}" for t, c in absent.items())
            + (": chance and every class average are over the classes present.")
        )
    return text


def grid_text(grid: dict) -> str:
    """What step 3's grid (``reports/ablation_grid.json``) shows, in words: the terms every cell trained on, the
    rankings step 3 decided (paired over garments and seeds), which cells' intervals clear chance, the extractor
    the validation garments chose and its seed spread."""
    terms, choice = grid["choice"]["grid"], grid["choice"]
    rates = terms.get("backbone_lr") or "none"
    seeds = grid["seeds"]
    lines = [
        f"Every cell trained with {len(seeds)} seeds ({', '.join(map(str, seeds))}: initial weights and the order "
        f"of the data) on every {terms['frame_stride']}th frame of each training drop for {terms['epochs']} "
        f"epochs (lr {terms['lr']:g}; a backbone's own rate: `{rates}`, chosen with these terms on the validation "
        f"garments) and was tested on every {terms['test_stride']}th frame of the unseen garments. A cell reads "
        "seed mean ± seed sd [95 % interval over garments and seeds]; a difference is paired (the same garments, "
        "matched seeds). On the first fold's few unseen garments (one of each shape) these intervals are narrower "
        "than 95 %: in simulation two cells of the same truth are said to differ far more often than 1 time in 20, "
        "so a difference near the edge of its interval is weak evidence "
        "([how far the intervals hold](../docs/study.md#seeds-behind-every-table)).",
        data_text(grid),
    ]
    lines += [text for text in (point_interval_text(grid),) if text]
    for task in TASK_CLASSES:
        if task not in grid["decided"]:
            continue
        chance = 1 / len(present_classes(grid, task))
        cells = {c: v[task] for c, v in grid["grid"].items() if task in v}
        above = [c for c, m in cells.items() if m["class_avg_ci95"][0] > chance]
        lines.append(
            f"**{task.capitalize()}** (chance {100 * chance:.0f} %): "
            + comparison_sentence(task, grid["decided"][task], cells, first_fold_garments(grid))
            + f" Interval above chance: {', '.join(above) or 'none'} ({len(above)} of {len(cells)} cells)."
        )
    scores = ", ".join(f"{c} {v['val_cross_entropy']:.2f}" for c, v in choice["candidates"].items())
    spread = grid.get("extractor_seeds", {})
    seed_line = "; ".join(
        f"{t} {pct(v['class_avg_acc'])} ± {pct(v['class_avg_acc_sd'])} "
        f"({', '.join(pct(x) for x in v['class_avg_acc_by_seed'])})"
        for t, v in spread.items()
        if len(v["seeds"]) > 1
    )
    lines.append(
        f"The extractor, chosen by the validation cross-entropy of the kept epoch (mean over tasks and seeds; "
        f"{scores}): **{grid['selected']}**, then trained on every fold for {choice['extractor']['epochs']} epochs "
        f"on every {choice['extractor']['frame_stride']}th frame; steps 4 and 5 read its first seed"
        + (
            f". Its seed spread on fold {next(iter(spread.values()))['fold']} (class average, seed mean ± sd, each "
            f"seed): {seed_line}."
            if seed_line
            else "."
        )
    )
    return "\n\n".join(lines)


def paper_tables(ablation_dir: str | Path) -> list:
    """Step 3's Tables 1 (shape) and 2 (weight), this run's rows next to the paper's, each with its title:
    accuracies to a tenth, the validation cross-entropy to a hundredth, seconds whole."""
    tables = []
    for t, title in (("shape", "Table 1 · shape"), ("weight", "Table 2 · weight")):
        if not files.paper_table(ablation_dir, t).is_file():
            continue
        index = ["Feature extractor", "Source"]
        table = read_stage_table(files.paper_table(ablation_dir, t), "ablation", tuple(index)).set_index(index)
        styled = table.style.set_caption(title).format(precision=1, na_rep="")
        for column, digits in (("val CE", "{:.2f}"), ("s", "{:.0f}"), ("seeds", "{:.0f}")):
            if column in table.columns:
                styled = styled.format(digits, subset=[column], na_rep="")
        tables.append(styled)
    return tables
