"""A dvc repro killed in every stage reruns to the metrics of the uninterrupted tiny run (``tiny_reference``:
tests/conftest.py). A file of its own, so that it runs beside tests/test_pipeline_e2e.py on the other worker."""

import json
import os
import sys
from pathlib import Path

import pytest

from tests.tiny_project import make_tiny_project
from tests.tiny_project import run as _run

pytestmark = pytest.mark.slow


def _repro_killed_when(work, pattern: str, timeout: float = 600) -> bool:
    """Start ``dvc repro`` in its own process group and SIGKILL the whole group as soon as a file matching
    ``pattern`` appears under ``work`` (a stage mid-way); False if the run finished first."""
    import signal
    import subprocess
    import time

    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}"}
    proc = subprocess.Popen(
        ["dvc", "repro"],
        cwd=work,
        env=env,
        start_new_session=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.monotonic() + timeout
    while proc.poll() is None and time.monotonic() < deadline:
        if any(work.glob(pattern)):
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
            return True
        time.sleep(0.05)
    return False


def test_a_killed_dvc_repro_reruns_to_the_same_metrics(request, tmp_path):
    """SIGKILL the whole dvc repro once in every stage (import, segmentation, mid-ablation with a per-epoch
    checkpoint written, mid-LSTM, continuous, report), rerunning after each kill, then run it to the end:
    the metrics equal those of the uninterrupted run."""
    work = make_tiny_project(tmp_path / "repo", {"continuous": {"precision": "fp32"}})
    for stage, pattern in (
        ("import", "reports/01_import.ipynb"),
        ("segment", "reports/02_segment.ipynb"),
        ("ablation", "build/checkpoints/ablation/*-fold1*.pt"),
        ("lstm", "build/checkpoints/lstm/fold*/*.pt"),
        ("continuous", "reports/05_continuous.ipynb"),
        ("report", "reports/06_report.ipynb"),
    ):
        assert _repro_killed_when(work, pattern), f"dvc repro finished before it could be killed in {stage}"
    assert not (work / "reports/index.html").exists()
    final = _run(["dvc", "repro"], work)
    assert final.returncode == 0, final.stdout[-3000:] + final.stderr[-3000:]
    # asked for only now: the other worker builds the reference run while this one kills its own
    tiny_reference = request.getfixturevalue("tiny_reference")
    for name in ("import", "segment", "ablation", "lstm", "continuous", "../ablation_grid", "../continuous_summary"):
        got = json.loads((work / f"reports/metrics/{name}.json").read_text())
        assert got == json.loads((tiny_reference / f"reports/metrics/{name}.json").read_text()), name
    assert (work / "reports/index.html").is_file()
