"""The tiny pipeline's outputs run on in other processes: queued DVC experiments, the ablation notebook under
torchrun, step 4 in one process, a stage meeting bad input. On a copy of the tiny run of its own
(``tiny_copy``: tests/conftest.py), so that this file runs on one worker while tests/test_pipeline_e2e.py changes
the shared run on another."""

import json
import sys

import pytest

from tests.tiny_project import run as _run

pytestmark = pytest.mark.slow  # every test here runs or reads the tiny pipeline


def test_the_ablation_notebook_trains_under_torchrun(tiny_copy, tmp_path):
    """nproc 2: the notebook launches torchrun (2 CPU processes, Gloo), then picks the finished run up."""
    out = tmp_path / "abl"
    run = _run(
        [
            "papermill",
            "-k",
            "python3",
            "notebooks/03_ablation.ipynb",
            str(tmp_path / "03.ipynb"),
            "-p",
            "params_path",
            "params.yaml",
            "-p",
            "overrides",
            '{"epochs": 1, "learning_curve": "", "run.nproc": 2}',
            "-p",
            "out_dir",
            str(out),
            "-p",
            "checkpoint_dir",
            str(tmp_path / "ck"),
            "-p",
            "metrics_path",
            str(tmp_path / "m.json"),
            "-p",
            "grid_path",
            str(tmp_path / "grid.json"),
            "-p",
            "plots_dir",
            str(tmp_path / "plots"),
            "-p",
            "progress",
            "False",
        ],
        tiny_copy,
    )
    assert run.returncode == 0, run.stderr[-3000:]
    assert (tmp_path / "ck" / "torchrun.json").is_file()
    grid = json.loads((tmp_path / "grid.json").read_text())
    for cell in ("compact-depth", "alexnet-depth"):  # the grid's cells, every seed: the extractor's candidates
        for seed in grid["seeds"]:
            assert (tmp_path / "ck" / f"{cell}-shape+weight-fold1-stride4-test4-seed{seed}.done.pt").is_file()
        assert set(grid["grid"][cell]) == {"shape", "weight"}
    # epochs 1 makes the extractor's terms the grid's: fold 1's extractor is the grid's cell itself (no run of its
    # own), and only the chosen cell trains on fold 2, with the first seed
    assert not list((tmp_path / "ck").glob("*-fold1-stride4-seed*.done.pt"))
    assert [p.name for p in (tmp_path / "ck").glob("*-fold2-stride4-seed*.done.pt")] == [
        f"{grid['selected']}-shape+weight-fold2-stride4-seed{grid['seeds'][0]}.done.pt"
    ]
    assert (out / "fold1" / "selected.json").is_file()
    assert json.loads((tmp_path / "m.json").read_text())["selected"] == grid["selected"]
    assert grid["extractor"]["shape"]["epoch"] == 1  # the override, not params.yaml's epochs


def test_step_4_in_one_process_trains_what_two_worker_processes_trained(tiny_copy, tmp_path):
    """The pipeline trained step 4's two folds in two worker processes (params.yaml: run.fold_processes 2); one
    process retrains them to the same metrics and bit-identical models (every model trains on one thread)."""
    out = tmp_path / "lstm"
    folders = {"out_dir": out, "checkpoint_dir": tmp_path / "ck", "metrics_path": tmp_path / "m.json"}
    args = [a for k, v in {**folders, "plots_dir": tmp_path / "plots"}.items() for a in ("-p", k, str(v))]
    overrides = ["-p", "overrides", '{"run.fold_processes": 1}', "-p", "progress", "False"]
    cmd = ["papermill", "-k", "python3", "notebooks/04_lstm.ipynb", str(tmp_path / "04.ipynb"), *args, *overrides]
    run = _run(cmd, tiny_copy)
    assert run.returncode == 0, run.stderr[-3000:]
    assert "processes)" not in run.stderr  # no worker pool with one worker
    assert json.loads((tmp_path / "m.json").read_text()) == json.loads(
        (tiny_copy / "reports/metrics/lstm.json").read_text()
    )
    import torch

    models = sorted(p.relative_to(out) for p in out.rglob("*.pt"))
    assert len(models) >= 2 * 2 * 4  # 2 folds x 2 tasks x 4 models, and the further seed's
    for rel in models:
        ours = torch.load(out / rel, weights_only=True)["model"]
        theirs = torch.load(tiny_copy / "build/lstm" / rel, weights_only=True)["model"]
        assert ours.keys() == theirs.keys() and all(torch.equal(ours[k], theirs[k]) for k in ours), rel


def test_steps_4_and_5_on_each_extractor_seed_give_the_pipelines_own_figures_for_its_first(tiny_copy, tmp_path):
    """benchmarks/bench_extractor_seeds.py on the tiny run: fold 1's extractor of every step-3 seed through steps 4
    and 5 (the first one's row read from the pipeline's own models, and checked by the script against step 5's
    fold-1 figures: it exits non-zero when they differ), every step-4 seed on each; the other extractor's models
    are trained, so its figures are its own."""
    out = tmp_path / "seeds.json"
    from tests.tiny_project import REPO

    script = REPO / "benchmarks/bench_extractor_seeds.py"
    run = _run([sys.executable, str(script), "--repo", str(tiny_copy), "--out", str(out)], tiny_copy)
    assert run.returncode == 0, run.stderr[-3000:]
    result = json.loads(out.read_text())
    grid = json.loads((tiny_copy / "reports/ablation_grid.json").read_text())
    assert result["extractor_seeds"] == grid["seeds"] and len(result["step4_seeds"]) == 2
    figures = result["figures"]
    assert set(figures) == {str(s) for s in grid["seeds"]}
    for own in figures.values():
        assert set(own) == {"shape", "weight"}
        for models in own.values():
            kinds = ("paper", "sequence", "motion", "frame")
            assert set(models) == {"frames_ma", *kinds, *(f"{k} shuffled" for k in kinds)}
            assert all(
                len(by_seed) == 2 and all(0 <= a <= 100 for a in by_seed.values()) for by_seed in models.values()
            )
    first, second = (figures[str(s)] for s in grid["seeds"])
    assert first != second  # another extractor's feature maps: other figures
    assert "| shape | paper |" in run.stdout and "| weight | sequence |" in run.stdout


def test_a_stage_that_meets_bad_input_ends_with_the_message_alone(tmp_path):
    """A CpdynError in a stage notebook is shown as its message, the last thing papermill prints, without
    a traceback through cpdyn's code; the stage still fails."""
    from tests.tiny_project import REPO

    run = _run(
        [
            sys.executable,
            "-m",
            "cpdyn.notebook_run",  # as dvc.yaml runs every stage: papermill's command line
            "-k",
            "python3",
            "notebooks/01_import.ipynb",
            str(tmp_path / "out.ipynb"),
            "-p",
            "overrides",
            json.dumps({"source": str(tmp_path / "nope")}),
            "-p",
            "out_dir",
            str(tmp_path / "import"),
            "-p",
            "metrics_path",
            str(tmp_path / "m.json"),
        ],
        REPO,
    )
    assert run.returncode != 0
    lines = [line for line in (run.stdout + run.stderr).splitlines() if line.strip()]
    assert (
        lines[-1] == f"CaptureImportError: {tmp_path / 'nope'}: the capture folder does not exist; "
        "check import.source in params.yaml or the SOURCE argument"
    )
    assert "cpdyn/capture_import/" not in run.stderr and "raise CaptureImportError" not in run.stderr
    assert "Traceback" not in run.stderr and "PapermillExecutionError" not in run.stderr  # no wall around it
    assert run.returncode == 1
    executed = json.loads((tmp_path / "out.ipynb").read_text())
    errors = [o for c in executed["cells"] for o in c.get("outputs", []) if o["output_type"] == "error"]
    assert len(errors) == 1 and errors[0]["traceback"] == [lines[-1]]


def test_two_queued_experiments_run_at_once_each_with_its_own_metrics(tiny_copy, tmp_path):
    """``dvc queue start -j 2``: two experiments of step 5's margin, run side by side from the committed run (each
    reproduces the continuous stage, its target: the stages before it are up to date and restored, the report
    after it is left out), each with the metrics of its own params."""
    import time

    work = tiny_copy
    git = ["git", "-c", "user.name=cpdyn tests", "-c", "user.email=tests@cpdyn"]
    for cmd in ([*git, "add", "-A"], [*git, "commit", "-q", "-m", "the tiny run"]):
        done = _run(cmd, work)
        assert done.returncode == 0, done.stderr[-2000:]
    margins = ("0.15", "0.35")
    for margin in margins:
        queued = _run(["dvc", "exp", "run", "--queue", "-S", f"continuous.margin={margin}", "continuous"], work)
        assert queued.returncode == 0, queued.stderr[-2000:]
    started = _run(["dvc", "queue", "start", "-j", "2"], work)
    assert started.returncode == 0, started.stderr[-2000:]
    deadline = time.time() + 900
    while time.time() < deadline:
        status = _run(["dvc", "queue", "status"], work).stdout
        if "Running" not in status and "Queued" not in status:
            break
        time.sleep(2)
    assert status.count("Success") == 2, status + _run(["dvc", "queue", "logs", "-a"], work).stdout[-3000:]
    shown = json.loads(_run(["dvc", "exp", "show", "--json"], work).stdout)
    exps = [e for commit in shown for e in (commit.get("experiments") or []) for e in e.get("revs", [])]
    by_margin = {}
    for exp in exps:
        data = exp["data"]
        margin = str(data["params"]["params.yaml"]["data"]["continuous"]["margin"])
        by_margin[margin] = data["metrics"]["reports/metrics/continuous.json"]["data"]
    assert set(by_margin) == set(margins), by_margin.keys()
    ours = json.loads((work / "reports/metrics/continuous.json").read_text())
    for m, v in by_margin.items():  # the margin moves the early stop only: the full-sequence decision is the run's
        assert v["shape"]["continuous_acc"] == ours["shape"]["continuous_acc"], m
        assert v["weight"]["continuous_acc"] == ours["weight"]["continuous_acc"], m
