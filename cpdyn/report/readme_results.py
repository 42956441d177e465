"""The README's results, made from the committed metrics (``reports/``) so that they cannot go stale:
``python -m cpdyn.report.readme_results README.md`` rewrites the block between the two markers, and
``tests/test_readme.py`` checks that the committed README holds exactly what the committed metrics give.
Every figure here is read from a stage's file; nothing is computed but rounding."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from cpdyn.errors import CpdynError, run_command
from cpdyn.evaluation.tables import motion_claims, pooled_garments, seed_pooled, widened_claims
from cpdyn.labels import TASK_CLASSES
from cpdyn.metrics import ci, pct
from cpdyn.report.pages import (
    comparison_sentence,
    first_fold_garments,
    point_interval_text,
    present_classes,
    seed_cell_text,
)
from cpdyn.stage_files import read_stage_json

START = "<!-- results: made by `python -m cpdyn.report.readme_results README.md` from reports/; do not edit by hand -->"
END = "<!-- end of the results made from reports/ -->"
TITLES = {"compact": "compact CNN", "alexnet": "AlexNet", "vgg16": "VGG16", "resnet18": "ResNet18"}


def _cell_title(name: str) -> str:
    backbone, _, modality = name.rpartition("-")
    return f"{TITLES.get(backbone, backbone)} {'RGB' if modality == 'rgb' else modality}"


def grid_tables(grid: dict) -> str:
    """Tables 1 and 2 of the grid, one row per cell: seed mean ± sd, the interval over garments and seeds, the seed
    ensemble, each seed, and the validation cross-entropy (seed mean)."""
    out = []
    for task in TASK_CLASSES:
        cells = {c: v[task] for c, v in grid["grid"].items() if task in v}
        if not cells:
            continue
        out += [
            f"| {task} (chance {100 / len(present_classes(grid, task)):.0f}) | "
            "seed mean ± sd [95 % garments × seeds] | seed ensemble | "
            "each seed | val CE |",
            "| --- | --- | --- | --- | --- |",
        ]
        for name, m in cells.items():
            seeds = " / ".join(pct(v) for v in m["class_avg_acc_by_seed"])
            out.append(
                f"| {_cell_title(name)} | {seed_cell_text(m)} | {pct(m['ensemble_class_avg_acc'])} "
                f"{ci(m['ensemble_ci95'])} | {seeds} | {m['val_cross_entropy']:.2f} |"
            )
        out.append("")
    points = point_interval_text(grid)
    if points:
        out += [points, ""]
    return "\n".join(out)


def extractor_text(grid: dict, ablation: dict) -> str:
    candidates = grid["choice"]["candidates"]
    scores = ", ".join(f"{_cell_title(c)} {v['val_cross_entropy']:.2f}" for c, v in candidates.items())
    spread = grid.get("extractor_seeds", {})
    text = (
        f"**Extractor**: the candidate with the lowest validation cross-entropy, seed mean ({scores}): "
        f"**{_cell_title(grid['selected'])}**, then trained on every fold. Single frame, unseen garments, class "
        "average: "
        + ", ".join(f"{t} {pct(ablation[f'{t}_test_class_avg_acc'])} %" for t in TASK_CLASSES if t in spread)
        + " (the first seed on every fold)"
    )
    if spread and len(next(iter(spread.values()))["seeds"]) > 1:
        first = next(iter(spread.values()))
        text += f"; its {len(first['seeds'])} seeds on fold {first['fold']}: " + ", ".join(
            f"{t} {pct(v['class_avg_acc'])} ± {pct(v['class_avg_acc_sd'])} "
            f"({' / '.join(pct(x) for x in v['class_avg_acc_by_seed'])})"
            for t, v in spread.items()
        )
    return text + "."


STEP5_MODELS = {"paper": "paper's LSTM", "sequence": "GRU sequence classifier", "motion": "motion input"}
STEP5_MODELS |= {"frame": "frame readout (its control)"}


def step5_table(continuous: dict, dynamics: dict) -> str:
    """The folds pooled, per task: the single frame, the single frames' moving average, each of step 4's models
    (seed mean, seed-pooled interval, and the seed ensemble), the majority class and, for weight, the shape
    prior."""
    models = [k for k in STEP5_MODELS if any(k in dynamics.get(t, {}) for t in continuous)]
    head = ["single frame", "single frames' MA (no dynamics)", *(STEP5_MODELS[k] for k in models), "majority"]
    rows = [f"| pooled over the folds | {' | '.join(head)} | shape prior, true / predicted shape |"]
    rows.append("| --- " * (len(head) + 2) + "|")
    for t, s in continuous.items():
        b = s["baselines"]
        cells = [pct(s["single_frame_acc"]), f"{pct(s['frame_ma_acc'])} {ci(s['frame_ma_ci95'])}"]
        for k in models:
            m = dynamics.get(t, {}).get(k)
            ensemble = f"; ensemble {pct(m['seed_ensemble']['continuous_acc'])}" if m and "seed_ensemble" in m else ""
            cells.append(f"{pct(m['continuous_acc'])} {ci(m['continuous_ci95'])}{ensemble}" if m else "")
        cells.append(pct(b["majority_acc"]))
        prior = (
            f"{pct(b['shape_prior_true_shape_acc'])} / {pct(b['shape_prior_predicted_shape_acc'])}"
            if "shape_prior_true_shape_acc" in b
            else ""
        )
        rows.append(f"| {t} | {' | '.join(cells)} | {prior} |")
    return "\n".join(rows)


def verdict_lines(verdicts: dict, dynamics: dict, garments: int | None = None) -> str:
    """Step 5's verdicts: does the motion tell (per task), which targets are met, which noise they include; with
    ``garments`` (those the pooled intervals resample), the motion's claims tested again with the intervals widened
    for so few (``widened_claims``)."""
    lines = []
    for t, v in verdicts["motion"].items():
        best = v["best_against_frame_ma"]
        m = dynamics[t][best]
        by_seed = ", ".join(f"{100 * s['minus_frame_ma']:+.1f}" for s in m["seeds"]["per_seed"].values())
        lines.append(
            f"* **Does the motion tell, {t}?** {'Yes' if v['tells'] else 'Not shown in this run'}: "
            f"models that beat the single frames' moving average: {', '.join(v['beats_frame_ma']) or 'none'}; "
            f"that read the frames' order: {', '.join(v['reads_order']) or 'none'}; the largest gain over averaging, "
            f"{best}, {100 * m['minus_frame_ma']:+.1f} {ci(m['minus_frame_ma_ci95'])} points "
            f"(seeds: {by_seed})."
        )
    retest = widened_claims(
        [c for t, v in verdicts["motion"].items() for c in motion_claims(t, dynamics[t], v)], garments
    )
    if retest:
        lines.append(f"* {retest}")
    met = [r for r in verdicts["targets"] if r["met"]]
    missed = [r for r in verdicts["targets"] if not r["met"]]
    word = lambda r: (
        f"{r['target']} {pct(r['value'])} against {pct(r['threshold'])}"
        + (  # noqa: E731
            f" (lower bound {pct(r['lower'])} against {pct(r['lower_min'])})" if r["lower"] is not None else ""
        )
    )
    lines.append(
        f"* **Targets** met: {'; '.join(map(word, met)) or 'none'}. "
        f"**Missed**: {'; '.join(map(word, missed)) or 'none'}."
    )
    noise = verdicts.get("noise")
    if noise:
        spread = noise.get("extractor_seed_sd", {})
        lines.append(
            f"* Step 5's intervals resample {seed_pooled(noise['included'])}; they leave out {noise['not_included']}"
            + (
                "; its seed sd on fold 1: " + ", ".join(f"{t} {pct(v)} points" for t, v in spread.items())
                if spread
                else ""
            )
            + "."
        )
    return "\n".join(lines)


def render(reports_dir: str | Path) -> str:
    """The README's results block, markers included, from ``reports_dir``'s committed files."""
    reports = Path(reports_dir)
    grid = read_stage_json(reports / "ablation_grid.json", "ablation")
    ablation = read_stage_json(reports / "metrics" / "ablation.json", "ablation")
    continuous = read_stage_json(reports / "continuous_summary.json", "continuous")
    dynamics = read_stage_json(reports / "metrics" / "dynamics.json", "continuous")
    verdicts = read_stage_json(reports / "metrics" / "verdicts.json", "continuous")
    terms = grid["choice"]["grid"]
    seeds = grid["seeds"]
    rankings = "\n".join(
        f"* **{t.capitalize()}**: "
        + comparison_sentence(
            t, grid["decided"][t], {c: v[t] for c, v in grid["grid"].items() if t in v}, first_fold_garments(grid)
        )
        for t in TASK_CLASSES
        if t in grid["decided"]
    )
    lstm_seeds = next(iter(next(iter(dynamics.values())).values()))["seeds"]["seeds"]
    first = continuous[next(iter(continuous))]
    parts = [
        START,
        f"**Tables 1 and 2, the backbone/modality grid** (fold {grid['folds'][0]}: its unseen garments, every "
        f"{terms['test_stride']}th frame; class-average accuracy %). Every cell trains from random weights with "
        f"{len(seeds)} seeds ({', '.join(map(str, seeds))}) on every {terms['frame_stride']}th frame for "
        f"{terms['epochs']} epochs; the interval resamples garments and seeds:",
        "",
        grid_tables(grid),
        "What the grid can tell (paired differences, the same garments and matched seeds; a cell beats another "
        "only where the interval of their difference excludes zero):",
        "",
        rankings,
        "",
        extractor_text(grid, ablation),
        "",
        f"**Step 5**, {len(grid['folds'])} folds pooled ({first['sequences']} unseen test sequences of "
        f"{first['garments']} garments; step 4's models: seed means over "
        f"{len(lstm_seeds)} seeds with seed-pooled 95 % intervals over garments, and the seed ensemble: the seeds' "
        "probabilities averaged before the decision):",
        "",
        step5_table(continuous, dynamics),
        "",
        verdict_lines(verdicts, dynamics, pooled_garments(continuous)),
        END,
    ]
    return "\n".join(parts)


def replace_block(text: str, block: str, path) -> str:
    """``text`` with the block between the markers replaced by ``block``."""
    if START not in text or END not in text:
        raise CpdynError(f"{path}: no results markers ({START!r} ... {END!r}); add them where the results go")
    head, _, rest = text.partition(START)
    _, _, tail = rest.partition(END)
    return head + block + tail


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description="Rewrite the README's results from the committed metrics.")
    parser.add_argument("readme", type=Path)
    parser.add_argument("--reports", type=Path, default=Path("reports"))
    args = parser.parse_args(argv)
    from cpdyn.atomic import write_text

    def run():
        write_text(args.readme, replace_block(args.readme.read_text(), render(args.reports), args.readme))
        return 0

    return run_command("cpdyn readme_results", run)


if __name__ == "__main__":
    sys.exit(main())
