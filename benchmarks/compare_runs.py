"""How far a whole run of the study moved from the committed one: every README figure and every claim.

    python benchmarks/compare_runs.py [--committed HEAD] [--run reports] [--labels "EPYC AVX2" "this run"] [--moved]

Run the study on another machine (``dvc repro``), then compare its ``reports/`` with the committed one (a git
revision, or a folder holding another run's reports). Per figure of the README's results (the grid's seed means,
seed ensembles and seeds, the single-frame headline and the extractor's seeds, step 5's moving average and step
4's models): both values, the difference, the committed 95 % interval and whether the run's value lies inside it,
and the difference in seed standard deviations where the figure has one. Per claim the report makes (which grid
cell beats which, the extractor chosen, step 5's verdicts, the targets met): both runs' answers, and whether a
difference is a reversal (A beats B against B beats A) or a claim that one run shows and the other cannot tell.
"""

from __future__ import annotations

import argparse
import json
import subprocess
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
FILES = {
    "grid": "ablation_grid.json",
    "ablation": "metrics/ablation.json",
    "continuous": "continuous_summary.json",
    "dynamics": "metrics/dynamics.json",
    "verdicts": "metrics/verdicts.json",
}
MODELS = {"paper": "paper's LSTM", "sequence": "GRU", "motion": "motion input", "frame": "frame readout"}


def read_reports(source: str) -> dict:
    """The files of a run's reports: ``source`` is a folder, or a git revision of this repository's
    ``reports/``."""
    folder = Path(source)
    if folder.is_dir():
        return {k: json.loads((folder / f).read_text()) for k, f in FILES.items()}
    show = lambda f: subprocess.check_output(["git", "show", f"{source}:reports/{f}"], cwd=REPO)  # noqa: E731
    return {k: json.loads(show(f)) for k, f in FILES.items()}


def figures(r: dict) -> dict[str, tuple[float, list | None, float | None]]:
    """Every figure of the README's results: name -> (value, 95 % interval or None, seed sd or None)."""
    out = {}
    for cell, tasks in r["grid"]["grid"].items():
        for task, m in tasks.items():
            out[f"grid {cell} {task}: seed mean"] = (m["class_avg_acc"], m["class_avg_ci95"], m["class_avg_acc_sd"])
            out[f"grid {cell} {task}: seed ensemble"] = (m["ensemble_class_avg_acc"], m["ensemble_ci95"], None)
            for seed, v in zip(m["seeds"], m["class_avg_acc_by_seed"], strict=True):
                # a single seed against the interval over garments and seeds, and the seeds' spread
                out[f"grid {cell} {task}: seed {seed}"] = (v, m["class_avg_ci95"], m["class_avg_acc_sd"])
    for task, m in r["grid"].get("extractor_seeds", {}).items():
        out[f"extractor fold {m['fold']} {task}: seed mean"] = (m["class_avg_acc"], None, m["class_avg_acc_sd"])
    for task, s in r["continuous"].items():
        out[f"single frame {task}"] = (r["ablation"][f"{task}_test_class_avg_acc"], None, None)
        out[f"step 5 {task}: single frames' MA"] = (s["frame_ma_acc"], s["frame_ma_ci95"], None)
        for key, title in MODELS.items():
            m = r["dynamics"].get(task, {}).get(key)
            if m is None:
                continue
            sd = m.get("seeds", {}).get("continuous_acc_std")
            out[f"step 5 {task}: {title}, seed mean"] = (m["continuous_acc"], m["continuous_ci95"], sd)
            if "seed_ensemble" in m:
                e = m["seed_ensemble"]
                out[f"step 5 {task}: {title}, seed ensemble"] = (e["continuous_acc"], e["continuous_ci95"], None)
    return out


def claims(r: dict) -> dict[str, str]:
    """Every claim the report makes: name -> its answer (a winner's name, "tie", "yes" or "no")."""
    out = {}
    for task, d in r["grid"]["decided"].items():
        out[f"grid {task}: highest seed mean"] = d["leader"]
        for pair in d["leader_vs_others"] + d["depth_vs_rgb"]:
            a, b = sorted((pair["a"], pair["b"]))
            out[f"grid {task}: {a} against {b}"] = pair["verdict"]
    out["extractor chosen"] = r["grid"]["selected"]
    for task, v in r["verdicts"]["motion"].items():
        for key, title in MODELS.items():
            if key in r["dynamics"].get(task, {}) and key != v.get("control"):
                out[f"step 5 {task}: the {title} beats the single frames' MA"] = _yes(key in v["beats_frame_ma"])
                out[f"step 5 {task}: the {title} reads the frames' order"] = _yes(key in v["reads_order"])
        out[f"step 5 {task}: the motion tells"] = _yes(v["tells"])
    for t in r["verdicts"]["targets"]:
        out[f"target {t['target']} met"] = _yes(t["met"])
    return out


def _yes(flag: bool) -> str:
    return "yes" if flag else "no"


def claim_change(a: str | None, b: str | None, choice: bool = False) -> str:
    """How a claim's answer moved between two runs: "same"; "reversed" (one winner of a paired test against the
    other); "one run only" (a winner or "yes" against "tie" or "no": shown in one run, not shown in the other);
    "compared in one run only" (absent in one); "another choice" (``choice``: an answer picked without a test,
    such as the highest seed mean)."""
    if a == b:
        return "same"
    if a is None or b is None:
        return "compared in one run only"
    if choice:
        return "another choice"
    if {"tie", "no"} & {a, b}:
        return "one run only"
    return "reversed"


CHOICES = ("highest seed mean", "extractor chosen")


def compare(committed: dict, run: dict) -> tuple[list[dict], list[dict]]:
    """The figures' rows and the claims' rows of the comparison."""
    fa, fb = figures(committed), figures(run)
    rows = []
    for name in [n for n in fa if n in fb]:
        (a, ci, sd), (b, _, _) = fa[name], fb[name]
        rows.append(
            {
                "figure": name,
                "committed": a,
                "run": b,
                "difference": b - a,
                "interval": ci,
                "inside": None if ci is None else ci[0] <= b <= ci[1],
                "in_sd": abs(b - a) / sd if sd else None,
            }
        )
    ca, cb = claims(committed), claims(run)
    said = [{"claim": n, "committed": ca.get(n), "run": cb.get(n)} for n in dict.fromkeys([*ca, *cb])]
    for row in said:
        row["change"] = claim_change(row["committed"], row["run"], row["claim"].endswith(CHOICES))
    return rows, said


def moved_far(row: dict) -> bool:
    """A figure outside the committed interval, or more than 2 seed sds from the committed value."""
    return row["inside"] is False or (row["in_sd"] is not None and row["in_sd"] > 2)


def markdown(rows: list[dict], said: list[dict], labels: tuple[str, str], only_moved: bool = False) -> str:
    """The summary, the table of the figures (``only_moved``: those that ``moved_far``) and the claims that
    differ."""
    pct = lambda v: f"{100 * v:.1f}"  # noqa: E731
    with_ci = [r for r in rows if r["inside"] is not None]
    outside = [r["figure"] for r in with_ci if not r["inside"]]
    moved = [c for c in said if c["change"] != "same"]
    shown = [c for c in said if c["committed"] not in (None, "tie", "no") and not c["claim"].endswith(CHOICES)]
    tested = [c for c in shown if c["run"] is not None]
    kept = [c for c in tested if c["change"] == "same"]
    lines = [
        f"{len(rows)} figures: {len(with_ci) - len(outside)} of the {len(with_ci)} with an interval lie inside the "
        f"committed 95 % interval" + (f"; outside: {', '.join(outside)}" if outside else "") + ".",
        f"{len(said)} claims: {len(said) - len(moved)} the same; "
        + ", ".join(
            f"{sum(c['change'] == k for c in moved)} {k}"
            for k in ("reversed", "one run only", "another choice", "compared in one run only")
        )
        + f". Of the committed run's {len(shown)} claims that something beats, reads or tells something (or that a "
        f"target is met), this run tests {len(tested)}, and {len(kept)} of them hold in it.",
        "",
        f"Figures {'outside the committed interval or more than 2 seed sds away' if only_moved else 'all'}:",
        "",
        f"| figure | {labels[0]} | {labels[1]} | difference | committed 95 % interval | inside | abs(difference) / "
        "seed sd |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in [r for r in rows if moved_far(r)] if only_moved else rows:
        ci = f"[{pct(r['interval'][0])}, {pct(r['interval'][1])}]" if r["interval"] else ""
        inside = "" if r["inside"] is None else ("yes" if r["inside"] else "**no**")
        sd = "" if r["in_sd"] is None else f"{r['in_sd']:.2f}"
        lines.append(
            f"| {r['figure']} | {pct(r['committed'])} | {pct(r['run'])} | {100 * r['difference']:+.1f} | {ci} | "
            f"{inside} | {sd} |"
        )
    lines += ["", f"| claim that differs | {labels[0]} | {labels[1]} | how |", "| --- | --- | --- | --- |"]
    lines += [f"| {c['claim']} | {c['committed'] or '-'} | {c['run'] or '-'} | {c['change']} |" for c in moved]
    return "\n".join(lines)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--committed", default="HEAD", help="a git revision, or a folder of another run's reports")
    parser.add_argument("--run", default=str(REPO / "reports"), help="the run's reports folder")
    parser.add_argument("--labels", nargs=2, default=("committed", "this run"))
    parser.add_argument("--moved", action="store_true", help="list only the figures that moved far")
    args = parser.parse_args(argv)
    rows, said = compare(read_reports(args.committed), read_reports(args.run))
    print(markdown(rows, said, tuple(args.labels), only_moved=args.moved))


if __name__ == "__main__":
    main()
