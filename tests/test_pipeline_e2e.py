"""The whole DVC pipeline on a tiny profile, so that the notebooks never rot."""
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import yaml

from tests.conftest import REPO

SAMPLE = REPO / "data" / "captures"
# two shapes; garment 1 of each is the unseen test garment, garment 2 gives a training and a validation video
VIDEOS = ["pant_1/move1", "pant_2/move1", "pant_2/move2", "towel_1/move1", "towel_2/move1", "towel_2/move2"]
TINY = {"segment": {"size": 32},
        "ablation": {"backbones": "alexnet", "modalities": "depth", "head": "16", "epochs": 2, "batch_size": 16},
        "lstm": {"epochs": 2, "batch_size": 8},
        "continuous": {"n_boot": 100}}


def _run(cmd, cwd):
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}"}
    return subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=900)


def test_dvc_repro_tiny_profile(tmp_path):
    assert SAMPLE.exists(), f"{SAMPLE} is missing: run 'make setup' (it runs 'dvc pull')"
    work = tmp_path / "repo"
    work.mkdir()
    for item in ("dvc.yaml", "notebooks", "cpdyn"):
        src = REPO / item
        (shutil.copytree(src, work / item, ignore=shutil.ignore_patterns("__pycache__")) if src.is_dir() else shutil.copy(src, work / item))
    captures = work / "captures"
    captures.mkdir()
    for name in ("session.json", "catalogue.csv"):
        shutil.copy(SAMPLE / name, captures / name)
    for video in VIDEOS:
        shutil.copytree(SAMPLE / video, captures / video)
    params = yaml.safe_load((REPO / "params.yaml").read_text())
    params["import"]["source"] = "captures"
    for section, values in TINY.items():
        params[section].update(values)
    (work / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
    for cmd in (["git", "init", "-q"], ["dvc", "init", "-q"], ["dvc", "config", "core.analytics", "false"]):
        assert _run(cmd, work).returncode == 0

    first = _run(["dvc", "repro"], work)
    assert first.returncode == 0, first.stdout[-3000:] + first.stderr[-3000:]

    imported = json.loads((work / "reports/metrics/import.json").read_text())
    assert imported == {"layout": "raw", "frames": 96, "videos": 6, "garments": 4, "skipped_count": 0}
    seg = json.loads((work / "reports/metrics/segment.json").read_text())
    assert seg["frames"] == 96 and seg["size"] == 32 and seg["iou_mean"] >= 0.93
    abl = json.loads((work / "reports/metrics/ablation.json").read_text())
    assert set(abl["grid"]) == {"alexnet-depth"} and set(abl["grid"]["alexnet-depth"]) == {"shape", "weight"}
    lstm = json.loads((work / "reports/metrics/lstm.json").read_text())
    assert lstm["shape"]["epochs"] == 2 and lstm["weight"]["val_mse_per_element"] > 0
    cont = json.loads((work / "reports/metrics/continuous.json").read_text())
    for task in ("shape", "weight"):
        assert cont[task]["sequences"] == 2  # pant_1 and towel_1, one drop each
        for key in ("single_frame_acc", "continuous_acc", "continuous_ci95", "early_acc", "baselines"):
            assert key in cont[task]
    confusion = json.loads((work / "reports/plots/continuous/confusion_shape.json").read_text())
    assert sorted(r["actual"] for r in confusion) == ["pant", "towel"]
    for page in ("03_ablation", "04_lstm", "05_continuous"):
        html = (work / f"reports/{page}.html").read_text()
        visible = re.sub(r"<(style|script)[^>]*>.*?</\1>", "", html, flags=re.S)
        assert "data:image/png;base64" in html, page
        for bad in ("Traceback", "Error", "Warning", "warn("):
            assert bad not in visible, (page, bad, visible[max(0, visible.find(bad) - 300):visible.find(bad) + 300])
    assert "Table 1" in (work / "reports/03_ablation.html").read_text()
    assert "Moving-average confusion matrices" in (work / "reports/05_continuous.html").read_text()
    html = (work / "reports/02_segment.html").read_text()
    assert "Mean IoU against the ground-truth masks" in html and "data:image/png;base64" in html
    assert "Traceback" not in html and "import_captures(" not in (work / "reports/01_import.html").read_text()  # no code cells

    status = _run(["dvc", "status"], work)
    assert status.returncode == 0 and "up to date" in status.stdout, status.stdout
    again = _run(["dvc", "repro"], work)
    assert again.returncode == 0 and "didn't change" in again.stdout and "Running stage" not in again.stdout, again.stdout

    shown = _run(["dvc", "metrics", "show", "--json"], work)
    assert shown.returncode == 0 and '"iou_mean"' in shown.stdout and '"continuous_acc"' in shown.stdout and '"single_frame_acc"' in shown.stdout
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
