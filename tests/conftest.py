"""Shared fixtures: small capture folders written directly (no physics), in both layouts."""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest

os.environ.setdefault("MPLBACKEND", "Agg")

REPO = Path(__file__).resolve().parents[1]
GREEN_BGR = (56, 140, 41)


def _frame(h: int, w: int, t: int, rng: np.random.Generator):
    """A green scene with one red garment blob that moves with t; returns bgr, depth_mm, mask."""
    bgr = np.empty((h, w, 3), np.uint8)
    bgr[:] = GREEN_BGR
    depth = np.full((h, w), 1500, np.uint16)
    mask = np.zeros((h, w), np.uint8)
    cy, cx = h // 2 + t, w // 2
    cv2.ellipse(mask, (cx, cy), (w // 6, h // 5), 0, 0, 360, 255, -1)
    bgr[mask > 0] = (40, 40, 200)
    depth[mask > 0] = 1400 - 5 * t
    depth[0, :] = 0  # a missing row, as a real sensor has
    return bgr, depth, mask


def make_raw_capture(
    root: Path, garments=(("towel", 1), ("pant", 1)), drops: int = 1, frames: int = 5, size=(60, 80), seed: int = 0
) -> Path:
    h, w = size
    rng = np.random.default_rng(seed)
    root.mkdir(parents=True, exist_ok=True)
    (root / "session.json").write_text(json.dumps({"layout": "cpdyn-raw", "width": w, "height": h, "fps": 30.0}))
    cat = [
        {"garment": f"{s}_{n}", "shape": s, "number": n, "grams": 150.0 if s == "towel" else 320.0} for s, n in garments
    ]
    pd.DataFrame(cat).to_csv(root / "catalogue.csv", index=False)
    for shape, n in garments:
        for k in range(1, drops + 1):
            d = root / f"{shape}_{n}" / f"move{k}"
            for sub in ("rgb", "depth", "mask"):
                (d / sub).mkdir(parents=True, exist_ok=True)
            for f in range(1, frames + 1):
                bgr, depth, mask = _frame(h, w, f, rng)
                cv2.imwrite(str(d / "rgb" / f"{f:03d}.png"), bgr)
                cv2.imwrite(str(d / "depth" / f"{f:03d}.png"), depth)
                cv2.imwrite(str(d / "mask" / f"{f:03d}.png"), mask)
    return root


def make_release(
    root: Path,
    garments=(("pant", 1, "medium"), ("towel", 2, "light")),
    drops: int = 1,
    frames: int = 4,
    depth_bits: int = 8,
    with_csv: bool = True,
    original_repo: bool = False,
) -> Path:
    """The published layout: flat folders of *_depth_masked.png / *_rgb_masked.png (480x640) and split CSVs."""
    from cpdyn.labels import NUMBER_WORDS, SHAPES, WEIGHT_CLASSES

    depth_dir = root / "Database" / "Real" / "depth" if original_repo else root / "depth"
    rgb_dir = root / "Database" / "Real" / "rgb" if original_repo else root / "rgb"
    depth_dir.mkdir(parents=True, exist_ok=True)
    rgb_dir.mkdir(parents=True, exist_ok=True)
    rows = []
    rng = np.random.default_rng(1)
    for shape, n, weight in garments:
        for k in range(1, drops + 1):
            for f in range(1, frames + 1):
                bgr, depth, mask = _frame(480, 640, f, rng)
                masked_depth = np.where(mask > 0, depth, 0)
                if depth_bits == 8:
                    masked_depth = np.where(mask > 0, 255 - (masked_depth // 10) % 200, 0).astype(np.uint8)
                base = f"{shape}_{n}_move{k}_{f:03d}"
                cv2.imwrite(str(depth_dir / f"{base}_depth_masked.png"), masked_depth)
                cv2.imwrite(str(rgb_dir / f"{base}_rgb_masked.png"), bgr * (mask[..., None] > 0))
                sid = SHAPES.index(shape) if shape in SHAPES else 9
                rows.append(
                    [
                        f"{base}_depth_masked.png",
                        f"{shape}_{NUMBER_WORDS[n - 1]}",
                        shape.upper(),
                        weight,
                        sid,
                        sid + 1,
                        WEIGHT_CLASSES.index(weight),
                    ]
                )
    if with_csv:
        csv_dir = root / "csv_clothes" / "real" / "depth" if original_repo else root
        csv_dir.mkdir(parents=True, exist_ok=True)
        table = pd.DataFrame(rows, columns=["Name", "Clothing", "Category", "Weight", "ID", "No", "ID_W"])
        half = len(table) // 2
        table.iloc[:half].to_csv(csv_dir / "LOOD_25_full.csv", index=False)
        table.iloc[half:].to_csv(csv_dir / "LOOD_75_full.csv", index=False)
    return root


def tree_digest(root: Path) -> dict[str, str]:
    """sha256 of every file under root, with its mtime: proves raw data was not modified."""
    out = {}
    for p in sorted(root.rglob("*")):
        if p.is_file():
            out[str(p.relative_to(root))] = hashlib.sha256(p.read_bytes()).hexdigest() + f":{p.stat().st_mtime_ns}"
    return out


@pytest.fixture
def raw_capture(tmp_path):
    return make_raw_capture(tmp_path / "captures")


@pytest.fixture
def release(tmp_path):
    return make_release(tmp_path / "release")


def _build_tiny_run(root: Path) -> None:
    """The whole pipeline on the tiny profile in ``root / "repo"``, dvc plots with the offline template (as make
    setup configures it), a copy of its metrics, as first written, in ``root / "reference"``, and of the whole
    repo in ``root / "pristine"``."""
    import shutil
    import sys

    from tests.tiny_project import make_tiny_project
    from tests.tiny_project import run as run_in

    # the continuous stage in fp32, so that cpdyn stream's probabilities compare tightly
    work = make_tiny_project(root / "repo", {"continuous": {"precision": "fp32"}})
    first = run_in(["dvc", "repro"], work)
    assert first.returncode == 0, first.stdout[-3000:] + first.stderr[-3000:]
    assert run_in([sys.executable, "-m", "cpdyn.report.plots_html", ".dvc/plots/offline.html"], work).returncode == 0
    assert run_in(["dvc", "config", "plots.html_template", "plots/offline.html"], work).returncode == 0
    shown = run_in(["dvc", "plots", "show", "-o", "dvc_plots"], work)
    assert shown.returncode == 0, shown.stderr[-2000:]
    reference = root / "reference" / "reports"
    shutil.copytree(work / "reports" / "metrics", reference / "metrics")
    for name in ("ablation_grid.json", "continuous_summary.json"):
        shutil.copy(work / "reports" / name, reference / name)
    shutil.copytree(work, root / "pristine", symlinks=True)  # what ``tiny_copy`` copies: never changed


@pytest.fixture(scope="session")
def _tiny_built(tmp_path_factory, worker_id) -> Path:
    """The tiny run, built once for the whole session: by the first pytest-xdist worker that asks, under a file
    lock in the folder the workers share, the others waiting for it (a failed build fails theirs with its message)."""
    import shutil
    import traceback

    from filelock import FileLock

    base = tmp_path_factory.getbasetemp()
    shared = base.parent if worker_id != "master" else base
    root, failed = shared / "tiny", shared / "tiny.failed"
    with FileLock(str(shared / "tiny.lock")):
        if failed.is_file():
            pytest.fail(f"the tiny run failed in another worker:\n{failed.read_text()[-4000:]}")
        if not (root / "built").is_file():
            shutil.rmtree(root, ignore_errors=True)
            try:
                _build_tiny_run(root)
            except BaseException:
                failed.write_text(traceback.format_exc())
                raise
            (root / "built").write_text("ok\n")
    return root


@pytest.fixture(scope="session")
def tiny_run(_tiny_built) -> Path:
    """The whole pipeline, run once on the tiny profile: the repo dir. The tests of tests/test_pipeline_e2e.py use
    and change it (one worker runs that file); a test elsewhere reads ``tiny_reference``."""
    return _tiny_built / "repo"


@pytest.fixture(scope="session")
def tiny_reference(_tiny_built) -> Path:
    """The tiny run's metrics as its first ``dvc repro`` wrote them (``reports/metrics``, the grid and step 5's
    summary), apart from the repo the end-to-end tests change."""
    return _tiny_built / "reference"


@pytest.fixture(scope="module")
def tiny_copy(_tiny_built, tmp_path_factory) -> Path:
    """A copy of the tiny run's repo for one test file: its tests may change it, and run on another worker than
    tests/test_pipeline_e2e.py, which changes ``tiny_run`` meanwhile (git and DVC locks included), so the copy is
    made from the snapshot taken when the run was built (DVC hashes the copy's files again once: some seconds)."""
    import shutil

    copy = tmp_path_factory.mktemp("tiny_copy") / "repo"
    shutil.copytree(_tiny_built / "pristine", copy, symlinks=True)
    return copy


# The end-to-end files first, in this order, then the others by their number of tests, most first (what
# pytest-xdist's loadscope reorder would do; make test turns that off so that this order holds): one worker
# builds the tiny run and runs its file, the other runs the killed run and then the copy's file (by then the
# tiny run is built), and the many short files even the two out at the end.
FIRST_FILES = ("test_pipeline_e2e.py", "test_pipeline_killed.py", "test_pipeline_processes.py", "test_garment_count.py")


def pytest_collection_modifyitems(config, items):
    from collections import Counter

    tests = Counter(item.path.name for item in items)

    def order(item):
        name = item.path.name
        return (FIRST_FILES.index(name), 0) if name in FIRST_FILES else (len(FIRST_FILES), -tests[name])

    items.sort(key=order)  # stable: a file's tests stay together, in their order
