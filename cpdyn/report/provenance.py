"""What ran, where and with which params: each stage's notebook time, the revision, the machine and
precision, and every parameter of the run (the study report's last section)."""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import pandas as pd
import yaml

from cpdyn import config
from cpdyn.config import read_params

STAGE_REPORTS = {
    "import": "01_import",
    "segment": "02_segment",
    "ablation": "03_ablation",
    "lstm": "04_lstm",
    "continuous": "05_continuous",
}


STAGE_TITLES = {
    "import": "1 · capture import",
    "segment": "2 · segmentation",
    "ablation": "3 · backbone/modality ablation",
    "lstm": "4 · LSTM dynamics",
    "continuous": "5 · continuous evaluation",
}


def stage_timings(reports_dir: str | Path = "reports") -> pd.DataFrame:
    """Wall time of each stage's notebook, from the executed notebooks' papermill metadata."""
    rows = []
    for stage, name in STAGE_REPORTS.items():
        path = Path(reports_dir) / f"{name}.ipynb"
        if not path.is_file():
            continue
        meta = json.loads(path.read_text()).get("metadata", {}).get("papermill", {})
        rows.append(
            {
                "stage": STAGE_TITLES[stage],
                "notebook seconds": round(float(meta.get("duration") or 0.0), 1),
                "finished": str(meta.get("end_time", ""))[:19].replace("T", " "),
            }
        )
    table = pd.DataFrame(rows)
    if not table.empty:
        table.loc[len(table)] = {
            "stage": "total",
            "notebook seconds": round(table["notebook seconds"].sum(), 1),
            "finished": "",
        }
    return table


def _git(args: list[str], cwd: Path) -> str:
    try:
        return subprocess.run(["git", *args], cwd=cwd, capture_output=True, text=True, timeout=20).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return ""


def run_identity(repo: str | Path = ".") -> dict[str, str]:
    """The git commit (and whether the tree had changes), the DVC version and the lock file's
    record of each stage's outputs, at the time the report was made."""
    repo = Path(repo)
    commit = _git(["rev-parse", "--short", "HEAD"], repo) or "(not a git checkout)"
    dirty = _git(["status", "--porcelain", "--untracked-files=no"], repo)
    try:
        import dvc

        dvc_version = dvc.__version__
    except ImportError:  # pragma: no cover
        dvc_version = "?"
    lock = repo / "dvc.lock"
    outs = {}
    if lock.is_file():
        for stage, spec in (yaml.safe_load(lock.read_text()) or {}).get("stages", {}).items():
            outs[stage] = ", ".join(
                f"{o['path']} {str(o.get('md5', ''))[:8]}"
                for o in spec.get("outs", [])
                if str(o["path"]).startswith("build")
            )
    return {
        "git commit": commit + (" (with uncommitted changes)" if dirty else ""),
        "DVC": dvc_version,
        **{f"dvc.lock {s}": v for s, v in outs.items() if v},
    }


def run_machine(params_path: str | Path = "params.yaml") -> dict[str, str]:
    """What the networks ran on and in which precision (params.yaml's, the same on every machine): the figures
    of one precision differ from the other's, and so do those of CPUs whose kernels use other vector
    instructions."""
    import platform

    import torch

    cpu = platform.processor() or platform.machine()
    try:
        names = [
            ln.split(":", 1)[1].strip()
            for ln in Path("/proc/cpuinfo").read_text().splitlines()
            if ln.startswith("model name")
        ]
        cpu = names[0] if names else cpu
    except OSError:  # not Linux
        pass
    out = {
        "CPU": f"{cpu}, {os.cpu_count()} cores",
        # the vector instructions torch's CPU kernels run: another set rounds differently, and the figures move
        # as with another training seed
        "CPU kernels (torch)": torch.backends.cpu.get_cpu_capability(),
        "torch": torch.__version__,
    }
    if torch.cuda.is_available():
        out["GPU"] = torch.cuda.get_device_name(0)
    for section in ("ablation", "lstm", "continuous"):
        out[f"precision, {section}"] = config.load(section, params_path).precision
    return out


def params_table(params_path: str | Path = "params.yaml") -> pd.DataFrame:
    """Every parameter of the run, one row per key, grouped by stage."""
    params = read_params(params_path)
    rows = [
        {"stage": section, "param": key, "value": json.dumps(value) if not isinstance(value, str) else value}
        for section, values in params.items()
        for key, value in (values or {}).items()
    ]
    return pd.DataFrame(rows).set_index(["stage", "param"])


def run_table(repo: str | Path = ".", params_path: str | Path = "params.yaml") -> pd.DataFrame:
    """``run_identity`` and ``run_machine`` as one table: what ran, and on what."""
    return pd.Series({**run_identity(repo), **run_machine(params_path)}, name="value").to_frame()
