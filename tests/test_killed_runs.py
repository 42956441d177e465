"""A run killed with SIGKILL while it writes leaves the previous complete output (or none), never a mix,
and no worker process outlives it."""

import os
import signal
import subprocess
import sys
import textwrap
import time

import pandas as pd
import pytest

from tests.conftest import REPO, make_raw_capture, tree_digest
from tests.importing import run_import

pytestmark = pytest.mark.slow  # each test starts and kills a fresh interpreter


def _run_killed(code: str) -> subprocess.CompletedProcess:
    """Run ``code`` in a fresh interpreter; it is expected to kill itself with SIGKILL."""
    run = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)], cwd=REPO, capture_output=True, text=True, timeout=120
    )
    assert run.returncode == -signal.SIGKILL, run.stderr[-2000:]
    return run


KILL_AT = """
import os, signal
def kill_at(module, name, after=0):
    real, calls = getattr(module, name), []
    def wrapper(*args, **kwargs):
        if len(calls) >= after:
            os.kill(os.getpid(), signal.SIGKILL)
        calls.append(1)
        return real(*args, **kwargs)
    setattr(module, name, wrapper)
"""


def _visible(folder):
    return sorted(p.name for p in folder.iterdir() if not p.name.startswith("."))


@pytest.mark.parametrize("after", [0, 1, 2])
def test_an_import_killed_while_writing_leaves_the_previous_import(tmp_path, after):

    source = make_raw_capture(tmp_path / "c")
    out = tmp_path / "out"
    run_import(source, out, progress=False)
    previous = tree_digest(out)
    # a second, different import (one garment more) is killed at its 1st, 2nd or 3rd output file
    make_raw_capture(tmp_path / "c", garments=(("towel", 1), ("pant", 1), ("shirt", 1)))
    _run_killed(
        KILL_AT
        + f"""
import cpdyn.capture_import.run as ci
from tests.importing import run_import
kill_at(ci, "write_csv" if {after} < 2 else "write_json", after={after} if {after} < 2 else 0)
run_import({str(source)!r}, {str(out)!r}, progress=False)
"""
    )
    assert tree_digest(out) == previous  # the old manifest, videos and summary, together
    assert _visible(out) == ["import_summary.json", "manifest.csv", "videos.csv"]
    # the next run completes and replaces it
    run_import(source, out, progress=False)
    assert set(pd.read_csv(out / "videos.csv")["garment"]) == {"towel_1", "pant_1", "shirt_1"}


def test_a_first_import_killed_while_writing_leaves_nothing(tmp_path):
    source = make_raw_capture(tmp_path / "c")
    out = tmp_path / "out"
    _run_killed(
        KILL_AT
        + f"""
import cpdyn.capture_import.run as ci
from tests.importing import run_import
kill_at(ci, "write_json")
run_import({str(source)!r}, {str(out)!r}, progress=False)
"""
    )
    assert not out.exists() or _visible(out) == []


def test_a_segmentation_killed_while_writing_leaves_the_previous_one(tmp_path):
    from cpdyn.config import SegmentConfig
    from cpdyn.segmentation.run import segment_manifest

    source = make_raw_capture(tmp_path / "c")
    run_import(source, tmp_path / "import", progress=False)
    manifest = pd.read_csv(tmp_path / "import" / "manifest.csv")
    seg = tmp_path / "segment"
    segment_manifest(manifest, seg, SegmentConfig(input_px=32), workers=1, progress=False)
    previous = tree_digest(seg)
    _run_killed(
        KILL_AT
        + f"""
import pandas as pd
import cpdyn.segmentation.run as sg
kill_at(sg, "write_csv")
sg.segment_manifest(pd.read_csv({str(tmp_path / "import" / "manifest.csv")!r}), {str(seg)!r},
                    sg.SegmentConfig(input_px=48), workers=1, progress=False)
"""
    )
    assert tree_digest(seg) == previous


def test_a_checkpoint_killed_while_saving_keeps_the_previous_one(tmp_path):
    import torch

    from cpdyn.checkpoints import load_checkpoint, save_checkpoint

    path = tmp_path / "run.pt"
    save_checkpoint(path, epoch=1, model={"w": torch.ones(3)})
    _run_killed(f"""
import os, signal, torch
from cpdyn import checkpoints
real = torch.save
def save_half(obj, f):
    with open(f, "wb") as fh:
        fh.write(b"PK half a checkpoint")
    os.kill(os.getpid(), signal.SIGKILL)
torch.save = save_half
checkpoints.save_checkpoint({str(path)!r}, epoch=2, model={{"w": torch.zeros(3)}})
""")
    state = load_checkpoint(path)
    assert state["epoch"] == 1 and torch.equal(state["model"]["w"], torch.ones(3))
    assert [p.name for p in tmp_path.iterdir() if not p.name.startswith(".")] == ["run.pt"]


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().split(")")[-1].split()[0] != "Z"
    except FileNotFoundError:
        return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
def test_pool_workers_die_with_their_parent(tmp_path):
    """The import's (and synth's and segmentation's) process pool: SIGKILL the parent, its workers go too."""
    script = textwrap.dedent("""
        import os, sys, time
        from cpdyn.workers import process_pool
        pool = process_pool(2)
        futures = [pool.submit(time.sleep, 60) for _ in range(2)]
        time.sleep(1.0)
        print(" ".join(str(p) for p in pool._processes), flush=True)
        time.sleep(60)
    """)
    proc = subprocess.Popen([sys.executable, "-c", script], cwd=REPO, stdout=subprocess.PIPE, text=True)
    workers = [int(p) for p in proc.stdout.readline().split()]
    assert len(workers) == 2 and all(_alive(p) for p in workers)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(10)
    deadline = time.monotonic() + 10
    while any(_alive(p) for p in workers) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(_alive(p) for p in workers)
