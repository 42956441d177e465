"""A tiny copy of the project (12 sample videos, two folds, a tiny profile) for end-to-end tests and benchmarks."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from contextlib import chdir, contextmanager
from pathlib import Path

import pandas as pd
import yaml

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "data" / "captures"
# two shapes and two folds: fold k holds garment k of each shape out, garment k+1 validates, the third trains
VIDEOS = [f"{s}_{n}/move{k}" for s in ("pant", "towel") for n in (1, 2, 3) for k in (1, 2)]
TINY = {
    "segment": {"input_px": 32},
    "ablation": {
        "backbones": "compact,alexnet",
        "extractors": "compact,alexnet",
        "modalities": "depth",
        "grid_frame_stride": 4,
        "grid_epochs": 1,
        "frame_stride": 4,
        "head": "16",
        "epochs": 2,
        "batch_size": 16,
        "learning_curve": "1",
        "folds": "1,2",
        "seeds": 2,
    },
    "lstm": {"epochs": 2, "batch_size": 8, "sequence_epochs": 3, "seeds": 2},
    "continuous": {"n_boot": 100},
}


def run(cmd, cwd, timeout: int = 900) -> subprocess.CompletedProcess:
    """``cmd`` in ``cwd`` with this interpreter's scripts (dvc, papermill, cpdyn) first on PATH."""
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}"}
    return subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)


def make_tiny_project(work: Path, overrides: dict | None = None) -> Path:
    """dvc.yaml, notebooks, cpdyn, docs (the reports link to it) and 6 sample videos in ``work``, params.yaml
    on the tiny profile (``TINY``, then ``overrides`` per section), as a fresh git + DVC repository."""
    if not SAMPLE.exists():
        raise FileNotFoundError(f"{SAMPLE} is missing: run 'make setup' (it runs 'dvc pull')")
    work.mkdir(parents=True)
    for item in ("dvc.yaml", "notebooks", "cpdyn", "docs"):
        src = REPO / item
        (
            shutil.copytree(src, work / item, ignore=shutil.ignore_patterns("__pycache__", ".ipynb_checkpoints"))
            if src.is_dir()
            else shutil.copy(src, work / item)
        )
    captures = work / "captures"
    captures.mkdir()
    # a subset of the sample's session: its catalogue rows, and at least one drop of each garment declared
    garments = sorted({v.split("/")[0] for v in VIDEOS})
    catalogue = pd.read_csv(SAMPLE / "catalogue.csv")
    catalogue[catalogue["garment"].isin(garments)].to_csv(captures / "catalogue.csv", index=False)
    session = json.loads((SAMPLE / "session.json").read_text())
    session["config"]["drops"] = 1
    (captures / "session.json").write_text(json.dumps(session, indent=2))
    for video in VIDEOS:
        shutil.copytree(SAMPLE / video, captures / video)
    params = yaml.safe_load((REPO / "params.yaml").read_text())
    params["import"]["source"] = "captures"
    for section, values in TINY.items():
        params[section].update({**values, **(overrides or {}).get(section, {})})
    (work / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
    for cmd in (["git", "init", "-q"], ["dvc", "init", "-q"], ["dvc", "config", "core.analytics", "false"]):
        done = run(cmd, work)
        if done.returncode != 0:
            raise RuntimeError(f"{' '.join(cmd)} failed in {work}: {done.stderr[-2000:]}")
    return work


@contextmanager
def run_cache_probe(work: Path, stage_name: str):
    """A function ``has()``: whether DVC's run cache holds a run of ``stage_name`` of ``work`` under the key of
    its deps and params as they are on disk when it is called: what ``dvc repro`` looks up before it runs a
    changed stage (and, when found, restores: "Stage ... is cached - skipping run"). Asked of DVC itself, the
    way its restore does; nothing is checked out. The stage's other deps are hashed once, on entry; each call
    has DVC read its params files again (only they may change while the probe is open)."""
    from dvc.dependency.param import ParamsDependency
    from dvc.repo import Repo
    from dvc.stage.cache import _can_hash, _get_cache_hash
    from dvc.stage.serialize import to_single_stage_lockfile

    with chdir(work), Repo(".") as repo:
        (stage,) = repo.stage.collect(stage_name)
        stage.save_deps()  # the deps as they are now, not as dvc.lock has them
        hashable = _can_hash(stage)  # DVC keeps no run of a stage it cannot hash (nor looks one up)

        def has() -> bool:
            for dep in stage.deps:
                if isinstance(dep, ParamsDependency):
                    dep.save()
            if not hashable:
                return False
            # the run cache's key of the stage as it is now (StageCache._load's lookup, its _can_hash done once)
            runs = Path(repo.stage_cache._get_cache_dir(_get_cache_hash(to_single_stage_lockfile(stage), key=True)))
            return runs.is_dir() and any(runs.iterdir())

        yield has
