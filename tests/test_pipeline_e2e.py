"""The whole DVC pipeline on a tiny profile, so that the notebooks never rot."""
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import yaml

from tests.conftest import REPO

SAMPLE = REPO / "data" / "captures"
VIDEOS = ["pant_1/move1", "shirt_2/move1", "sweater_1/move2", "towel_3/move1", "tshirt_1/move1"]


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
    params["segment"]["size"] = 32
    (work / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
    for cmd in (["git", "init", "-q"], ["dvc", "init", "-q"], ["dvc", "config", "core.analytics", "false"]):
        assert _run(cmd, work).returncode == 0

    first = _run(["dvc", "repro"], work)
    assert first.returncode == 0, first.stdout[-3000:] + first.stderr[-3000:]

    imported = json.loads((work / "reports/metrics/import.json").read_text())
    assert imported == {"layout": "raw", "frames": 80, "videos": 5, "garments": 5, "skipped_count": 0}
    seg = json.loads((work / "reports/metrics/segment.json").read_text())
    assert seg["frames"] == 80 and seg["size"] == 32 and seg["iou_mean"] >= 0.93
    html = (work / "reports/02_segment.html").read_text()
    assert "Mean IoU against the ground-truth masks" in html and "data:image/png;base64" in html
    assert "Traceback" not in html and "import_captures(" not in (work / "reports/01_import.html").read_text()  # no code cells

    status = _run(["dvc", "status"], work)
    assert status.returncode == 0 and "up to date" in status.stdout, status.stdout
    again = _run(["dvc", "repro"], work)
    assert again.returncode == 0 and "didn't change" in again.stdout and "Running stage" not in again.stdout, again.stdout

    shown = _run(["dvc", "metrics", "show", "--json"], work)
    assert shown.returncode == 0 and '"iou_mean"' in shown.stdout
