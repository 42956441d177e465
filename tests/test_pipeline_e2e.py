"""The whole DVC pipeline on a tiny profile, so that the notebooks never rot (``tiny_run``: tests/conftest.py). The
killed run (tests/test_pipeline_killed.py) and the runs in other processes on a copy of this one
(tests/test_pipeline_processes.py) are files of their own, so that they run on the other worker."""

import json
import os
import re
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from tests.tiny_project import VIDEOS
from tests.tiny_project import run as _run

pytestmark = pytest.mark.slow  # every test here runs or reads the tiny pipeline


def test_dvc_repro_tiny_profile(tiny_run, tmp_path):
    work = tiny_run

    imported = json.loads((work / "reports/metrics/import.json").read_text())
    frames = sum(len(list((work / "captures" / v / "depth").glob("*.png"))) for v in VIDEOS)
    assert frames >= 8 * 16
    assert imported == {"layout": "raw", "frames": frames, "videos": 12, "garments": 6, "skipped_count": 0}
    seg = json.loads((work / "reports/metrics/segment.json").read_text())
    assert seg["frames"] == frames and seg["input_px"] == 32 and seg["iou_mean"] >= 0.93
    abl = json.loads((work / "reports/metrics/ablation.json").read_text())
    assert 0 <= abl["shape_test_acc"] <= 1 and 0 <= abl["weight_val_acc"] <= 1
    grid = json.loads((work / "reports/ablation_grid.json").read_text())
    assert set(grid["grid"]) == {"compact-depth", "alexnet-depth"}
    assert all(set(cell) == {"shape", "weight"} for cell in grid["grid"].values())
    # the extractor is the grid's best cell on the validation garments (cross-entropy, mean over tasks), never on
    # the test garments; each cell with its garment-level interval and its training cost
    val = {k: np.mean([c[t]["val_cross_entropy"] for t in c]) for k, c in grid["grid"].items()}
    assert abl["selected"] == grid["selected"] and val[abl["selected"]] == min(val.values())
    for cell in grid["grid"].values():
        for m in cell.values():
            assert m["class_avg_ci95"][0] <= m["class_avg_acc"] <= m["class_avg_ci95"][1] and m["train_tflop"] > 0
    assert grid["extractor"]["shape"]["frame_acc"] == abl["shape_test_acc"]  # the extractor's mean over folds
    split = pd.read_csv(work / "build/ablation/fold1/split.csv").groupby("split").garment.unique()
    assert sorted(split["val"]) == ["pant_2", "towel_2"] and sorted(split["test"]) == ["pant_1", "towel_1"]
    assert sorted(split["train"]) == ["pant_3", "towel_3"]  # validation holds out whole garments
    assert json.loads((work / "build/ablation/folds.json").read_text())["folds"] == [1, 2]
    assert abl["shape_test_acc_by_fold"].keys() == {"1", "2"}
    lstm = json.loads((work / "reports/metrics/lstm.json").read_text())
    assert set(lstm) == {"fold1", "fold2"}  # steps 4 and 5 run on every fold
    assert all(set(lstm[f]) == {"shape", "weight"} and lstm[f]["weight"]["val_mse_per_element"] > 0 for f in lstm)
    assert len(pd.read_csv(work / "reports/plots/lstm/fold2/shape.csv")) == 2  # the tiny profile's 2 epochs
    headline = json.loads((work / "reports/metrics/continuous.json").read_text())
    cont = json.loads((work / "reports/continuous_summary.json").read_text())
    assert headline["weight"]["continuous_acc"] == cont["weight"]["continuous_acc"] and len(headline["shape"]) == 7
    assert headline["shape"]["test_garments"] == 4 and headline["shape"]["test_sequences"] == 8  # both folds pooled
    assert headline["shape"]["frame_ma_acc"] == cont["shape"]["frame_ma_acc"]  # the LSTM's baseline, no LSTM
    for task in ("shape", "weight"):
        assert cont[task]["sequences"] == 8  # fold 1: pant_1 and towel_1, fold 2: pant_2 and towel_2, two drops each
        for key in ("single_frame_acc", "continuous_acc", "continuous_ci95", "early_acc", "baselines"):
            assert key in cont[task]
    confusion = json.loads((work / "reports/plots/continuous/confusion_shape.json").read_text())
    assert sorted({r["actual"] for r in confusion}) == ["pant", "towel"]
    assert len(confusion) == 8  # one row per test sequence, both folds
    for page in ("03_ablation", "04_lstm", "05_continuous", "index"):
        html = (work / f"reports/{page}.html").read_text()
        visible = re.sub(r"<(style|script)[^>]*>.*?</\1>", "", html, flags=re.S)
        assert 'src="data:image/png;base64' in html, page
        for bad in ("Traceback", "Error", "Warning", "warn("):
            assert bad not in visible, (page, bad, visible[max(0, visible.find(bad) - 300) : visible.find(bad) + 300])
    assert "Table 1" in (work / "reports/03_ablation.html").read_text()
    assert "Moving-average confusion matrices" in (work / "reports/05_continuous.html").read_text()
    index = (work / "reports/index.html").read_text()
    assert "Tables 1 and 2" in index and "03_ablation.html" in index and "git commit" in index
    assert "Does the motion tell?" in index and "Verdict:" in index and "lost when shuffled" in index
    assert not re.search(r'<(script|link|img|iframe)[^>]+(src|href)="(https?:)?//', index)  # nothing fetched from a CDN
    assert not re.search(r"\.\.\.\s*</td>", index)  # no table cell cut short (pandas' max_colwidth)
    # step 5 computes the accuracy in each phase of the drop; the report lays it out (and computes nothing)
    phases = pd.read_csv(work / "build/continuous/phase_accuracy.csv")
    assert set(phases.predictor) == {
        "single frame (step 3)",
        "LSTM window (step 5)",
        "continuous decision so far (step 5)",
    }
    assert {"approach", "fall"} <= set(phases.phase) and phases.accuracy.between(0, 100).all()
    by_model = pd.read_csv(work / "build/continuous/dynamics_phase_accuracy.csv")
    assert "frame readout (no change inputs)" in set(by_model.predictor)  # step 4's models by their registry titles
    assert "frame readout (no change inputs)" in index and "continuous decision so far (step 5)" in index

    # the streaming predictor, on either fold's models, agrees with the continuous-evaluation stage on every
    # test sequence of that fold
    sequences = pd.read_csv(work / "build/continuous/sequences.csv")
    assert len(sequences) == 16 and set(sequences["fold"]) == {1, 2}  # 4 test videos x 2 tasks per fold
    for fold in (2, 1):
        stream = _run(["cpdyn", "stream", "captures", "--model", "build", "--json", "--fold", str(fold)], work)
        assert stream.returncode == 0, stream.stderr[-3000:]
        lines = [json.loads(line) for line in stream.stdout.splitlines()]
        summaries = {d["video_id"]: d["summary"] for d in lines if "summary" in d}
        frames = {d["video_id"]: d for d in lines if "frame" in d}
        for r in sequences[sequences["fold"] == fold].itertuples():
            assert summaries[r.video_id][r.task]["decision"] == r.predicted, (fold, r.video_id, r.task)
            assert summaries[r.video_id]["frames"] == r.frames
    # one video: only its frames are read; the summary states the frames per second and the start-up
    one = _run(["cpdyn", "stream", "captures", "--model", "build", "--video", "pant_1_move1", "--summary-only"], work)
    assert one.returncode == 0, one.stderr[-3000:]
    assert re.search(r"^== pant_1_move1: \d+ frames at \d+ fps; decision: shape ", one.stdout, re.M), one.stdout
    assert re.search(
        r"streamed \d+ frames of 1 video\(s\) in [\d.]+ s: \d+ fps after a start-up of [\d.]+ s", one.stdout
    )
    windows = pd.read_csv(work / "build/continuous/windows.csv")
    last = windows[(windows.video_id == "pant_1_move1") & (windows.task == "shape")].sort_values("window").iloc[-1]
    streamed = frames["pant_1_move1"]["shape"]["window_probs"]  # the last frame's line of that video
    assert abs(streamed["pant"] - last["p_pant"]) < 2e-3

    # the dynamics models: step 5's tests per task and model, and the stream runs them frame by frame too
    dynamics = json.loads((work / "reports/metrics/dynamics.json").read_text())
    assert set(dynamics) == {"shape", "weight"} and set(dynamics["shape"]) == {"paper", "sequence", "motion", "frame"}
    for key in ("continuous_acc", "minus_frame_ma", "minus_frame_ma_ci95", "minus_shuffled", "minus_shuffled_ci95"):
        assert key in dynamics["weight"]["sequence"], key
    # every model is tested against the frame readout, the motion model without its change inputs
    assert "minus_readout_ci95" in dynamics["shape"]["motion"] and "minus_readout" not in dynamics["shape"]["frame"]
    # every model trains with each training seed (the tiny profile's 2); the first seed's in the fold folder
    paper = dynamics["shape"]["paper"]
    assert paper["seeds"]["seeds"] == [42, 43] and (work / "build/lstm/fold2/seed43/motion_weight.pt").is_file()
    assert paper["seeds"]["per_seed"]["42"]["continuous_acc"] == cont["shape"]["continuous_acc"]  # the same decision
    # the figures pool the seeds: the accuracy is their mean, the intervals resample garments of every seed
    per_seed = [paper["seeds"]["per_seed"][s]["continuous_acc"] for s in ("42", "43")]
    assert paper["continuous_acc"] == pytest.approx(np.mean(per_seed), abs=1e-4) and paper["sequences"] == 16
    assert paper["seeds"]["continuous_acc_mean"] == pytest.approx(np.mean(per_seed), abs=1e-4)
    beliefs = pd.read_csv(work / "build/continuous/dynamics_frames.csv")
    from cpdyn.continuous import sequence_decision
    from cpdyn.labels import TASK_CLASSES

    fold1 = set(sequences.loc[sequences["fold"] == 1, "video_id"])  # summaries: the last stream, fold 1's models
    for (kind, task, video), rows in beliefs[beliefs["video_id"].isin(fold1)].groupby(["model", "task", "video_id"]):
        probs = rows.sort_values("frame_index")[[f"p_{c}" for c in TASK_CLASSES[task]]].to_numpy()
        step5 = TASK_CLASSES[task][sequence_decision(probs)]
        assert summaries[video]["models"][kind][task]["decision"] == step5, (kind, task, video)
    seq_frame = frames["pant_1_move1"]["models"]["sequence"]["shape"]["window_probs"]
    last_belief = beliefs[
        (beliefs.model == "sequence") & (beliefs.task == "shape") & (beliefs.video_id == "pant_1_move1")
    ]
    assert abs(seq_frame["pant"] - last_belief.sort_values("frame_index").iloc[-1]["p_pant"]) < 2e-3

    # the explore notebook builds its widgets headless on this run
    explore = _run(
        [
            "papermill",
            "-k",
            "python3",
            "notebooks/explore.ipynb",
            str(tmp_path / "explore.ipynb"),
            "-p",
            "build_dir",
            str(work / "build"),
        ],
        work,
    )
    assert explore.returncode == 0, explore.stderr[-3000:]
    executed = (tmp_path / "explore.ipynb").read_text()
    assert "application/vnd.jupyter.widget-view+json" in executed and '"ename"' not in executed
    html = (work / "reports/02_segment.html").read_text()
    assert "Mean IoU against the ground-truth masks" in html and 'src="data:image/png;base64' in html
    assert (
        "Traceback" not in html and "import_captures(" not in (work / "reports/01_import.html").read_text()
    )  # no code cells

    status = _run(["dvc", "status"], work)
    assert status.returncode == 0 and _up_to_date(status.stdout), status.stdout
    again = _run(["dvc", "repro"], work)
    ran = re.findall(r"Running stage '([^']+)'", again.stdout)
    assert again.returncode == 0 and "didn't change" in again.stdout and ran == [], again.stdout
    # a comment in params.yaml changes its bytes: the check runs again, and nothing after it
    original = (work / "params.yaml").read_text()
    try:
        (work / "params.yaml").write_text(original + "# a note\n")
        noted = _run(["dvc", "repro"], work)
        assert noted.returncode == 0, noted.stdout[-2000:] + noted.stderr[-2000:]
        assert re.findall(r"Running stage '([^']+)'", noted.stdout) == ["check_params"], noted.stdout
        assert _up_to_date(_run(["dvc", "status"], work).stdout)
    finally:
        (work / "params.yaml").write_text(original)
    back = _run(["dvc", "repro"], work)
    assert re.findall(r"Running stage '([^']+)'", back.stdout) == ["check_params"], back.stdout

    shown = _run(["dvc", "metrics", "show", "--json"], work)
    assert (
        shown.returncode == 0
        and '"iou_mean"' in shown.stdout
        and '"continuous_acc"' in shown.stdout
        and '"single_frame_acc"' in shown.stdout
        and '"shape_test_acc"' in shown.stdout
        and '"grid"' not in shown.stdout  # the per-cell grid is its own file, not a metric
        and '"baselines"' not in shown.stdout  # so are step 5's baselines and intervals
    )
    plots = _run(["dvc", "plots", "show", "--json"], work)
    assert plots.returncode == 0, plots.stderr[-2000:]
    shown_plots = json.loads(plots.stdout)["data"]
    confusion_spec = json.dumps(shown_plots["Continuous weight decisions (one per test sequence)"])
    assert '"actual"' in confusion_spec and '"predicted"' in confusion_spec
    assert any("reports/plots/ablation" in key for key in shown_plots)
    assert _run(["git", "add", "-A"], work).returncode == 0
    assert _run(["git", "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "tiny"], work).returncode == 0
    exp = _run(["dvc", "exp", "show", "--no-pager", "--json"], work)
    assert exp.returncode == 0 and "continuous_acc" in exp.stdout, exp.stderr[-2000:]


def _changed(value):
    """Another value of the same type (only DVC reads it here: it need not be a valid param)."""
    if isinstance(value, bool):
        return not value
    if isinstance(value, (int, float)):
        return value + 1
    return f"{value}-changed"


def _keeps_runs(stage: dict) -> bool:
    """Whether DVC keeps run-cache entries of a dvc.yaml stage: not when one of its plain outs (not a metric or
    plot) is uncached (dvc/stage/__init__.py: run_cache=not no_cache_outs), as step 3's grid and step 5's summary."""
    for out in stage.get("outs", []):
        if isinstance(out, dict) and any(opts.get("cache") is False for opts in out.values()):
            return False
    return True


def test_a_changed_param_of_any_stage_is_not_restored_from_the_run_cache(tiny_run):
    """Every key of every section a stage reads: changed, the run cache holds no run for it, so dvc repro reruns
    the stage (DVC 3.67 leaves keys named size or nfiles out of the key and would restore the old value's
    output); unchanged, the cache does hold the stage's run, where DVC keeps runs (so the check can fail). Then
    for real, the segment stage: a changed segment.input_px reruns it, at the new size, and changing it back
    restores the first run's outputs from the cache."""
    import yaml

    from tests.tiny_project import run_cache_probe

    work = tiny_run
    params_path = work / "params.yaml"
    original = params_path.read_text()
    params = yaml.safe_load(original)
    dvc_yaml = (work / "dvc.yaml").read_text()
    stages = yaml.safe_load(dvc_yaml)["stages"]
    stages.pop("check_params")  # no params: it depends on params.yaml's bytes, and keeps no run (an uncached out)
    assert {name for name, stage in stages.items() if _keeps_runs(stage)} == {"import", "segment", "lstm", "report"}
    try:
        for name, stage in stages.items():
            sections = [s for s in stage["params"] if isinstance(s, str)] or list(params)  # report: params.yaml:
            with run_cache_probe(work, name) as has:
                assert has() == _keeps_runs(stage), name
                for section in sections:
                    for key, value in params[section].items():
                        if "${" + f"{section}.{key}" + "}" in dvc_yaml:
                            continue  # import.source names a dep: changing it points DVC at another folder
                        changed = {**params, section: {**params[section], key: _changed(value)}}
                        params_path.write_text(yaml.safe_dump(changed))
                        assert not has(), f"{name}: a change to {section}.{key} would be restored"
                params_path.write_text(original)
                assert has() == _keeps_runs(stage), f"{name}: the probe no longer finds the unchanged run"
    finally:
        params_path.write_text(original)

    seg = work / "reports/metrics/segment.json"
    assert json.loads(seg.read_text())["input_px"] == 32
    params_path.write_text(yaml.safe_dump({**params, "segment": {**params["segment"], "input_px": 24}}))
    try:
        changed = _run(["dvc", "repro", "--single-item", "segment"], work)
        assert changed.returncode == 0, changed.stdout[-3000:] + changed.stderr[-3000:]
        assert "Running stage 'segment'" in changed.stdout and "is cached" not in changed.stdout, changed.stdout
        assert json.loads(seg.read_text())["input_px"] == 24
    finally:
        params_path.write_text(original)
    back = _run(["dvc", "repro", "--single-item", "segment"], work)
    assert back.returncode == 0, back.stdout[-3000:] + back.stderr[-3000:]
    assert "Stage 'segment' is cached - skipping run" in back.stdout, back.stdout
    assert json.loads(seg.read_text())["input_px"] == 32
    assert _up_to_date(_run(["dvc", "status"], work).stdout)


def _up_to_date(status: str) -> bool:
    """``dvc status`` names no stage: every output is what the current code, data and params give."""
    return "Data and pipelines are up to date." in status


@pytest.mark.parametrize("key", ["size", "nfiles"])
def test_a_params_key_dvc_never_compares_fails_dvc_repro_with_the_named_error(tiny_run, key):
    import yaml

    work = tiny_run
    params_path = work / "params.yaml"
    original = params_path.read_text()
    params = yaml.safe_load(original)
    try:
        params_path.write_text(yaml.safe_dump({**params, "segment": {**params["segment"], key: 48}}))
        for target in (["segment"], []):  # the stage alone, or the whole pipeline: the check runs first
            done = _run(["dvc", "repro", *target], work)
            assert done.returncode != 0, done.stdout[-2000:]
            assert f"key segment.{key}: DVC leaves params named size or nfiles out of its comparison" in (
                done.stdout + done.stderr
            ), done.stdout[-2000:] + done.stderr[-2000:]
            assert "Running stage 'segment'" not in done.stdout and "Traceback" not in done.stdout + done.stderr
        params_path.write_text(yaml.safe_dump({**params, "segment": {**params["segment"], "input_pxx": 48}}))
        done = _run(["dvc", "repro"], work)
        assert done.returncode != 0 and "unknown key segment.input_pxx: did you mean input_px?" in done.stderr
    finally:
        params_path.write_text(original)
    # the file as it was when the check last passed; the refused runs removed the check's marker, so the check
    # runs again, and nothing after it
    done = _run(["dvc", "repro"], work)
    assert done.returncode == 0 and re.findall(r"Running stage '([^']+)'", done.stdout) == ["check_params"]


def test_report_pages_in_a_browser(tiny_run, tmp_path):
    """Headless Chromium opens every report page from disk: images load, links resolve, no error text."""
    from tests.browser import check_pages_in_browser, find_chromium

    if find_chromium() is None:
        if os.environ.get("CPDYN_REQUIRE_BROWSER"):
            pytest.fail("Chromium is required (CPDYN_REQUIRE_BROWSER is set) but not installed: run 'make browser'")
        pytest.skip("no Chromium here: 'make browser' installs Debian's package")
    pages = sorted((tiny_run / "reports").glob("*.html"))
    assert [p.name for p in pages] == [
        "01_import.html",
        "02_segment.html",
        "03_ablation.html",
        "04_lstm.html",
        "05_continuous.html",
        "index.html",
    ]
    shots = tmp_path / "shots"
    plots_page = tiny_run / "dvc_plots" / "index.html"
    assert not re.search(r'<script[^>]+src="(https?:)?//', plots_page.read_text())  # Vega inline, no CDN
    results = check_pages_in_browser([*pages, plots_page], shots)
    dvc_plots = results.pop(str(plots_page.resolve()))
    assert dvc_plots["charts"] >= 4 and dvc_plots["error_text"] is None, (
        dvc_plots
    )  # confusion and curve plots drew offline
    assert len(results) == len(pages)
    for path, r in results.items():
        name = Path(path).name
        assert "exception" not in r, (name, r)
        assert r["unloaded_images"] == 0, (name, r)
        assert r["images"] > 0 or name == "01_import.html", (name, r)  # every page but the import tables has figures
        assert r["broken_links"] == [], (name, r["broken_links"])
        assert r["error_text"] is None, (name, r["error_text"])
        assert len([h for h in r["links"] if h.endswith(".html")]) >= 6, name  # the bar links every report
        assert (shots / f"reports_{Path(name).stem}.png").stat().st_size > 10_000, name


def test_explore_functions_on_the_tiny_run(tiny_run, monkeypatch):
    """The explorer's plain functions and its widget wiring, called directly."""
    import numpy as np

    from cpdyn import explore
    from cpdyn.continuous import moving_average

    tables = explore.load_tables(tiny_run / "build")
    assert {"manifest", "videos", "split", "windows", "sequences"} <= set(tables)
    assert [v for _, v in explore.drops_of(tables["videos"], "pant_2")] == ["pant_2_move1", "pant_2_move2"]
    labels = dict((g, label) for label, g in explore.garment_options(tables["videos"], tables["split"]))
    assert "unseen in fold 1" in labels["pant_1"] and "unseen in fold 2" in labels["pant_2"]
    panels = explore.frame_panels(tables["manifest"], tiny_run / "build/segment", "pant_1_move1", 3)
    assert list(panels) == ["RGB", "depth", "mask", "masked depth (model input)"]
    assert all(p.dtype == np.uint8 and p.ndim == 3 and p.shape[2] == 3 for p in panels.values())
    traces = explore.window_traces(tables["windows"], "pant_1_move1", "shape")
    probs = traces[[f"p_{c}" for c in ("pant", "shirt", "sweater", "towel", "tshirt")]].to_numpy()
    assert np.allclose(
        traces[[f"ma_{c}" for c in ("pant", "shirt", "sweater", "towel", "tshirt")]].to_numpy(), moving_average(probs)
    )
    n_frames = int(tables["manifest"].groupby("video_id").size()["pant_1_move1"])
    assert traces["last_frame"].tolist() == list(range(3, n_frames + 1))
    seq = tables["sequences"]
    row = seq[(seq.task == "weight") & (seq.video_id == "towel_1_move1")].iloc[0]
    in_cell = explore.sequences_in_cell(seq, "weight", row.actual, row.predicted)
    assert "towel_1_move1" in in_cell and in_cell == sorted(in_cell)
    assert explore.confusion_table(seq, "shape").to_numpy().sum() == 8  # both folds' test sequences

    # the explorer draws without pyplot: while a figure is saved, none is registered with pyplot (the inline
    # backend would show such a figure again as a stray copy)
    import matplotlib.pyplot as plt
    from matplotlib.figure import Figure

    registered = []
    real_savefig = Figure.savefig

    def savefig(fig, *args, **kwargs):
        registered.append(list(plt.get_fignums()))
        return real_savefig(fig, *args, **kwargs)

    plt.close("all")
    monkeypatch.setattr(Figure, "savefig", savefig)
    assert (
        explore.panels_png(panels, "t")[:4] == b"\x89PNG" and explore.traces_png({"shape": traces}, 4)[:4] == b"\x89PNG"
    )
    assert registered == [[], []]

    ui = explore.Explorer(tiny_run / "build")
    captured_fps = json.loads((tiny_run / "build/import/import_summary.json").read_text())["fps"]
    assert ui.play.interval == int(1000 / captured_fps)  # plays at the captures' own rate by default
    ui.garment.value = "towel_2"
    assert [v for _, v in ui.drop.options] == ["towel_2_move1", "towel_2_move2"] and ui.frame.max == n_frames
    ui.frame.value = 5
    assert ui.images.value[:4] == b"\x89PNG" and "continuous decision" in ui.info.value  # unseen in fold 2
    ui.task.value, ui.actual.value, ui.predicted.value = "weight", row.actual, row.predicted
    assert list(ui.cell.options) == in_cell
    ui.show_sequence("towel_1_move1")
    assert ui.video_id == "towel_1_move1" and ui.frame.value == 1 and ui.traces.value[:4] == b"\x89PNG"
    assert "continuous decision" in ui.info.value
    # step 4's sequence classifier, its belief at every frame (frames 1..t seen)
    assert [v for _, v in ui.model.options] == ["paper", "sequence", "motion", "frame"]
    seq_traces = explore.model_traces(tables["dynamics_frames"], "pant_1_move1", "shape", "sequence")
    assert seq_traces["last_frame"].tolist() == list(range(1, n_frames + 1))
    ui.model.value = "sequence"
    assert ui.traces.value[:4] == b"\x89PNG" and ui.trace_tables()["shape"]["last_frame"].iloc[0] == 1


def _popen(cmd, cwd):
    import subprocess

    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}"}
    return subprocess.Popen(cmd, cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _text(path) -> str:
    try:
        return Path(path).read_text()
    except OSError:
        return ""


def _metrics(work) -> dict:
    files = [*sorted((work / "reports/metrics").glob("*.json")), work / "reports/continuous_summary.json"]
    return {p.name: p.read_bytes() for p in files}


def test_a_second_dvc_repro_at_once_is_refused_by_dvcs_lock_and_nothing_is_corrupted(tiny_run):
    import time

    work = tiny_run
    before = _metrics(work)
    first = _popen(["dvc", "repro", "-f", "-s", "report"], work)  # the report stage alone: some seconds of work
    lock = work / ".dvc" / "tmp" / "rwlock"
    deadline = time.time() + 60
    # DVC writes the stage's deps and outs into its rwlock under the pid of the repro that holds them
    while first.poll() is None and time.time() < deadline and f'"pid": {first.pid}' not in _text(lock):
        time.sleep(0.2)
    second = _run(["dvc", "repro"], work)
    out, err = first.communicate(timeout=600)
    assert first.returncode == 0, out[-2000:] + err[-2000:]
    assert second.returncode != 0 and "lock" in second.stderr.lower(), second.stderr[-2000:]
    assert _metrics(work) == before
    assert _run(["dvc", "status"], work).stdout.strip() == "Data and pipelines are up to date."


def test_an_output_corrupted_or_deleted_after_a_run_is_restored_by_dvc_with_the_same_metrics(tiny_run):
    work = tiny_run
    before = _metrics(work)
    npz = sorted((work / "build/segment").glob("*.npz"))[0]
    original = npz.read_bytes()
    npz.chmod(0o644)
    npz.write_bytes(original[:-100] + bytes(100))  # corrupted in place
    manifest = (work / "build/import/manifest.csv").read_bytes()
    (work / "build/import/manifest.csv").unlink()  # deleted
    status = _run(["dvc", "status"], work).stdout
    assert "modified:" in status and "deleted:" in status, status
    repro = _run(["dvc", "repro"], work)  # restored from DVC's cache: the stages' deps and params are unchanged
    assert repro.returncode == 0, repro.stdout[-3000:] + repro.stderr[-3000:]
    assert npz.read_bytes() == original and (work / "build/import/manifest.csv").read_bytes() == manifest
    assert _metrics(work) == before
    assert _run(["dvc", "status"], work).stdout.strip() == "Data and pipelines are up to date."


def test_two_imports_into_one_folder_at_once_equal_one_import(tiny_run, tmp_path):
    """Each import writes its tables atomically: two at once leave the tables one import writes, whole."""
    work = tiny_run
    cmd = ["cpdyn", "import", "captures", "--out", str(tmp_path / "both"), "--params", "params.yaml"]
    runs = [_popen(cmd, work) for _ in range(2)]
    for proc in runs:
        out, err = proc.communicate(timeout=600)
        assert proc.returncode == 0, err[-2000:]
    single = _run(["cpdyn", "import", "captures", "--out", str(tmp_path / "one"), "--params", "params.yaml"], work)
    assert single.returncode == 0, single.stderr[-2000:]
    for name in ("manifest.csv", "videos.csv"):
        assert (tmp_path / "both" / name).read_bytes() == (tmp_path / "one" / name).read_bytes(), name
    assert not [p for p in (tmp_path / "both").iterdir() if p.name.startswith(".")]  # no temporary file left
