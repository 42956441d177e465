"""How far the extractor's training seed moves steps 4 and 5, against step 4's own seeds (fold 1).

    python benchmarks/bench_extractor_seeds.py [--repo .] [--out FILE.json]

Steps 4 and 5 read the first seed's extractor on every fold: step 5's figures are seed means over step 4's seeds
and its intervals resample garments, but the extractor's seed is in neither. Step 3 trains fold 1's extractor with
every seed of ``ablation.seeds`` (its seed spread); this script runs steps 4 and 5 on fold 1 once per such
extractor, as the stages do: step 4's models with every seed of ``lstm.seeds`` on that extractor's feature maps
(``train_stage``, one thread, the extractors side by side in ``run.fold_processes`` processes), then step 5's tests
of them (``evaluate_fold``, on torch's default threads). The first extractor's row is the pipeline's own
(``build/lstm/fold1``, not trained again), and its figures must equal step 5's for fold 1
(``reports/continuous_summary.json``): the script checks that before it prints.

It prints, per task and model, for every extractor seed × step-4 seed, three figures of fold 1's unseen garments
(points): the accuracy of the moving-average decision, its gain over the single frames' moving average and what
it loses when the frames are shuffled in time (the two differences step 5's verdicts test). Of each: the mean, the
sd of step 4's seeds on one extractor, the extractor's own sd (the sd of the extractors' means less step 4's share
of it), the matched pairs' mean (step 4's seed s on extractor seed s), and, beside step 5's pooled interval of the
difference, that interval widened by the training noise it leaves out (an estimate: ``widened``). With three seeds
of each an sd is a rough estimate (2 degrees of freedom). Needs the default pipeline's steps 1 to 5 (``dvc
repro``); step 3's checkpoints (``build/checkpoints/ablation``) hold the extractor's other seeds. ``--table RESULT
REPORTS`` prints the table of a saved result again.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]


def spread(acc: np.ndarray) -> dict:
    """The seeds' figures of one model and task: ``acc[e, s]`` for extractor seed e (rows, the pipeline's first)
    and step-4 seed s (columns, the same seeds in the same order where they match), in points. Returns the mean,
    the pipeline's row (mean and sd over step 4's seeds: what step 5 reports), the sd of step 4's seeds pooled
    over the extractors (root mean of the rows' variances), the sd of the rows' means (the extractor seeds' means:
    it includes a third of step 4's variance with three seeds), the extractor component alone (a two-way random
    effects estimate, at zero where step 4's share exceeds it) and the matched pairs' mean and sd (the diagonal:
    NaN unless there are as many extractor seeds as step 4's)."""
    acc = np.asarray(acc, float)
    n_e, n_s = acc.shape
    rows = acc.mean(axis=1)
    within = float(np.sqrt(acc.var(axis=1, ddof=1).mean())) if n_s > 1 else 0.0
    between = float(rows.std(ddof=1)) if n_e > 1 else 0.0
    component = float(np.sqrt(max(between**2 - within**2 / n_s, 0.0)))
    diagonal = np.diagonal(acc) if n_e == n_s else np.full(1, np.nan)
    return {
        "mean": round(float(acc.mean()), 2),
        "first_extractor_mean": round(float(rows[0]), 2),
        "first_extractor_sd": round(float(acc[0].std(ddof=1)) if n_s > 1 else 0.0, 2),
        "step4_seed_sd": round(within, 2),
        "extractor_means_sd": round(between, 2),
        "extractor_sd": round(component, 2),
        "matched_mean": round(float(diagonal.mean()), 2),
        "matched_sd": round(float(diagonal.std(ddof=1)) if len(diagonal) > 1 else float("nan"), 2),
    }


def fold_figures(outs: dict) -> dict:
    """Step 5's figures of one fold per step-4 seed (``evaluate_fold``'s outcomes): task -> figure -> seed -> points.
    Per model ``{kind}``: the accuracy of the moving-average decision on the frames as recorded,
    ``{kind} shuffled``: on the frames shuffled in time; ``frames_ma``: the single frames' moving average."""
    figures: dict = {}
    for seed, out in outs.items():
        for task, models in out.motion.items():
            own = figures.setdefault(task, {})
            own.setdefault("frames_ma", {})[seed] = round(100 * float(np.mean(out.frame_ma_ok[task])), 4)
            for kind, ok in models.items():
                own.setdefault(kind, {})[seed] = round(100 * float(np.mean(ok["recorded"])), 4)
                own.setdefault(f"{kind} shuffled", {})[seed] = round(100 * float(np.mean(ok["shuffled"])), 4)
    return figures


def extractor_fold(repo: Path, extractor, selected: tuple[str, str], seed: int, fold: int, recipe, out: Path) -> Path:
    """A step-3 fold folder for step 4 whose extractor is ``seed``'s run of ``extractor`` on ``fold`` (its weights,
    ``selected.json``, the fold's split), as step 3 writes the first seed's."""
    import shutil

    from cpdyn import stage_files as files
    from cpdyn.ablation.outputs import save_selected

    own = [r for r in extractor if r.spec.seed == seed]
    folder = files.fold_dir(out, fold)
    folder.mkdir(parents=True)
    save_selected(folder, own, *selected, fold, recipe, {})
    shutil.copy(files.fold_dir(repo / "build/ablation", fold) / files.SPLIT, folder / files.SPLIT)
    return folder


def steps_4_and_5(repo: str, ablation_fold: str, lstm_fold: str, checkpoint_dir: str | None, threads: int) -> dict:
    """Step 4 on one fold folder of step 3 (``ablation_fold``) into ``lstm_fold`` (trained there unless
    ``checkpoint_dir`` is None: then ``lstm_fold`` holds the pipeline's models), then step 5's outcomes of it on the
    fold's unseen garments: ``fold_figures``. Runs in a worker process: step 4 on its threads (``THREADS``), step 5
    on ``threads``, as the stages run (step 5 on torch's default threads), so that the figures are the stages'."""
    from cpdyn import config
    from cpdyn import stage_files as files
    from cpdyn.dynamics.run import write_outputs
    from cpdyn.dynamics.train import THREADS, torch_threads, train_stage
    from cpdyn.evaluation.predict import evaluate_fold
    from cpdyn.tables import read_stage_table

    repo = Path(repo)
    params = repo / "params.yaml"
    lstm_cfg, cont_cfg = config.load("lstm", params), config.load("continuous", params)
    inputs = {"videos_csv": repo / "build/import/videos.csv", "segment_dir": repo / "build/segment"}
    fold = int(Path(ablation_fold).name.removeprefix("fold"))
    with torch_threads(THREADS):
        if checkpoint_dir is not None:
            trained = train_stage(
                **inputs,
                ablation_dir=ablation_fold,
                checkpoint_dir=checkpoint_dir,
                cfg=lstm_cfg,
                progress=False,
                device="cpu",
            )
            write_outputs(trained, lstm_cfg, lstm_fold, Path(checkpoint_dir) / "plots")
    with torch_threads(threads):  # step 5 as its stage runs it
        frame_pred = read_stage_table(
            repo / "build/ablation" / files.TEST_PREDICTIONS, "ablation", ("video_id", "task")
        )
        outs = evaluate_fold(
            cont_cfg,
            fold,
            **inputs,
            ablation_dir=ablation_fold,
            lstm_dir=lstm_fold,
            frame_pred=frame_pred,
            device="cpu",
        )
    return fold_figures(outs)


def run(repo: Path, processes: int) -> dict:
    """Every extractor seed of fold 1 through ``steps_4_and_5`` (the first from the pipeline's own folders):
    {"extractor_seeds", "step4_seeds", "figures": extractor seed -> task -> model -> step-4 seed -> accuracy}."""
    import torch

    from cpdyn import config
    from cpdyn import stage_files as files
    from cpdyn.ablation.grid import cell_train_config, plan
    from cpdyn.ablation.train import train_cells
    from cpdyn.dynamics.train import THREADS
    from cpdyn.frames import garment_numbers
    from cpdyn.workers import process_pool

    params = repo / "params.yaml"
    abl = config.load("ablation", params)
    videos_csv = repo / "build/import/videos.csv"
    grid_plan = plan(abl, garment_numbers(videos_csv))
    fold = grid_plan.folds[0]
    _, extractor, selected, _, _ = train_cells(
        abl,
        grid_plan,
        videos_csv=videos_csv,
        segment_dir=repo / "build/segment",
        checkpoint_dir=repo / "build/checkpoints/ablation",
        progress=False,
        device="cpu",
    )  # found finished in step 3's checkpoints
    seeds = sorted({r.spec.seed for r in extractor if r.spec.fold == fold})
    recipe = cell_train_config(grid_plan.train, selected[0], grid_plan.backbone_lr)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        jobs = {
            seeds[0]: (
                str(files.fold_dir(repo / "build/ablation", fold)),
                str(files.fold_dir(repo / "build/lstm", fold)),
                None,
            )
        }
        for seed in seeds[1:]:
            folder = extractor_fold(repo, extractor, selected, seed, fold, recipe, tmp / f"ablation-{seed}")
            jobs[seed] = (str(folder), str(tmp / f"lstm-{seed}" / folder.name), str(tmp / f"checkpoints-{seed}"))
        pool = process_pool(max(1, processes), start="spawn", torch_threads=THREADS)
        try:
            threads = torch.get_num_threads()  # torch's default here: step 5's
            futures = {seed: pool.submit(steps_4_and_5, str(repo), *job, threads) for seed, job in jobs.items()}
            figures = {seed: f.result() for seed, f in futures.items()}
        finally:
            pool.shutdown(cancel_futures=True)
    step4_seeds = list(config.load("lstm", params).seed_list())  # the seeds every job's step 4 trained
    return {"fold": fold, "extractor_seeds": seeds, "step4_seeds": step4_seeds, "figures": figures}


def check_first_row(result: dict, summary: dict) -> None:
    """The pipeline's extractor's row (the paper's LSTM and the single frames' moving average, step 4's seed
    mean) against step 5's own figures of the fold (``continuous_summary.json``): they must be the same."""
    fold, first = str(result["fold"]), result["figures"][result["extractor_seeds"][0]]
    for task, models in first.items():
        own = summary[task]["folds"][fold]
        for kind, key in (("paper", "continuous_acc"), ("frames_ma", "frame_ma_acc")):
            mine = float(np.mean(list(models[kind].values())))
            if abs(mine - 100 * own[key]) > 0.01:
                sys.exit(f"{task} {kind}: {mine:.2f} here against step 5's {100 * own[key]:.2f} for fold {fold}")


def quantities(result: dict, task: str) -> dict[str, dict[str, np.ndarray]]:
    """Per model of ``task``: its accuracy, its gain over the single frames' moving average and what it loses when
    the frames are shuffled (the two differences step 5's verdicts test), each as extractor seed × step-4 seed
    (points); and the single frames' moving average (``frames_ma``: its accuracy only)."""
    seeds_e, seeds_s = result["extractor_seeds"], result["step4_seeds"]
    figures = {e: result["figures"][e][task] for e in seeds_e}
    grid = lambda name: np.array([[figures[e][name][s] for s in seeds_s] for e in seeds_e])
    frames = grid("frames_ma")
    kinds = [k for k in figures[seeds_e[0]] if k != "frames_ma" and not k.endswith(" shuffled")]
    out = {"frames_ma": {"accuracy": frames}}
    for kind in kinds:
        acc = grid(kind)
        out[kind] = {"accuracy": acc, "minus_frame_ma": acc - frames, "minus_shuffled": acc - grid(f"{kind} shuffled")}
    return out


def widened(ci95, seed_sd: float, seeds: int, extractor_sd: float, folds: int) -> list[float]:
    """A pooled 95 % interval of step 5 (points) widened by the training noise it leaves out. Step 5 resamples
    garments, each with its sequences of every step-4 seed, so its interval is the seed mean's over garments: its sd
    is read as the half-width / 1.96, and added in quadrature are the seed mean's own noise (the pooled figure's sd
    over step 4's seeds, ``seed_sd``, over sqrt(``seeds``)) and the extractor's (one fold's sd, ``extractor_sd``,
    over sqrt(``folds``): every fold has an extractor of its own). An estimate: it takes every fold's extractor as
    noisy as fold 1's, and the sds from three seeds each."""
    low, high = ci95
    centre, sd = (low + high) / 2, (high - low) / 2 / 1.96
    half = 1.96 * np.sqrt(sd**2 + seed_sd**2 / seeds + extractor_sd**2 / folds)
    return [round(float(centre - half), 1), round(float(centre + half), 1)]


def signed(value: float, name: str) -> str:
    """A figure in points: a difference with its sign."""
    return f"{value:.1f}" if name == "accuracy" else f"{value:+.1f}"


def table(result: dict, dynamics: dict | None = None, folds: int = 1) -> list[str]:
    """The markdown table: per task, model and figure the mean over every extractor and step-4 seed, the sd of step
    4's seeds on one extractor, the extractor's own sd (``spread``), and the matched pairs' mean; with the run's
    step 5 figures (``dynamics``: reports/metrics/dynamics.json) each difference's pooled 95 % interval as step 5
    gives it and as ``widened`` by the noise of step 4's seed mean and of the run's ``folds`` extractors."""
    names = {"accuracy": "accuracy", "minus_frame_ma": "gain over the frames' MA", "minus_shuffled": "lost shuffled"}
    lines = [
        "| task | model | figure | mean (all seeds) | step 4's seed sd | extractor sd | matched seeds: mean "
        "| step 5's pooled 95 % interval | with both seeds' noise (estimate) |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for task in result["figures"][result["extractor_seeds"][0]]:
        for kind, figures in quantities(result, task).items():
            for name, grid in figures.items():
                s = spread(grid)
                pooled = wide = ""
                if dynamics is not None and name != "accuracy":
                    own = dynamics[task][kind]
                    ci = [100 * x for x in own[f"{name}_ci95"]]
                    seed_sd, n_seeds = 100 * own["seeds"][f"{name}_std"], len(own["seeds"]["seeds"])
                    pooled = f"[{ci[0]:+.1f}, {ci[1]:+.1f}]"
                    wide = "[{:+.1f}, {:+.1f}]".format(*widened(ci, seed_sd, n_seeds, s["extractor_sd"], folds))
                lines.append(
                    f"| {task} | {kind} | {names[name]} | {signed(s['mean'], name)} | {s['step4_seed_sd']:.1f} "
                    f"| {s['extractor_sd']:.1f} | {signed(s['matched_mean'], name)} | {pooled} | {wide} |"
                )
    return lines


def load_result(path) -> dict:
    """A result ``--out`` wrote, its seeds (JSON's string keys) as numbers again."""
    result = json.loads(Path(path).read_text())
    result["figures"] = {
        int(e): {
            t: {k: {int(s): a for s, a in by_seed.items()} for k, by_seed in own.items()} for t, own in tasks.items()
        }
        for e, tasks in result["figures"].items()
    }
    return result


def run_reports(reports: Path) -> tuple[dict, int]:
    """Step 5's figures of a run (``dynamics.json``) and its number of folds, from its reports folder."""
    dynamics = json.loads((reports / "metrics/dynamics.json").read_text())
    return dynamics, len(json.loads((reports / "ablation_grid.json").read_text())["folds"])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repo", type=Path, default=REPO, help="a repo where dvc repro has run (default: this one)")
    parser.add_argument("--out", type=Path, help="also write every figure as JSON here")
    parser.add_argument(
        "--table",
        nargs=2,
        type=Path,
        metavar=("RESULT", "REPORTS"),
        help="only print the table of a result --out wrote, with the step 5 figures of the run whose reports folder "
        "is REPORTS",
    )
    args = parser.parse_args()
    if args.table:
        print("\n".join(table(load_result(args.table[0]), *run_reports(args.table[1]))))
        return
    repo = args.repo.resolve()
    sys.path.insert(0, str(repo))
    from cpdyn import config

    processes = config.load("run", repo / "params.yaml").fold_processes
    result = run(repo, processes)
    check_first_row(result, json.loads((repo / "reports/continuous_summary.json").read_text()))
    if args.out:
        args.out.write_text(json.dumps(result, indent=1) + "\n")
    print(
        f"fold {result['fold']}: extractor seeds {result['extractor_seeds']} × step 4's seeds "
        f"{result['step4_seeds']}; the moving-average decision on the unseen garments, points (the first "
        "extractor's row equals step 5's fold-1 figures)"
    )
    print("\n".join(table(result, *run_reports(repo / "reports"))))


if __name__ == "__main__":
    main()
