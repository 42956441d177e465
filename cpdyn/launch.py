"""The torchrun launch of a training stage: ``run.nproc`` processes of ``python -m cpdyn.torchrun``, each running
the stage's own entry function, which trains the stage's runs into its checkpoint folder; the stage then finds
them finished, as it resumes an interrupted run. Steps 3 and 4 call ``launch`` from their ``run_stage`` with
their entry (``cpdyn.ablation.run.torchrun_entry``, ``cpdyn.dynamics.run.torchrun_entry``); the processes' side
is ``cpdyn.torchrun``, which imports no step."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path


def entry_name(entry: Callable) -> str:
    """``"module:function"`` of a module-level function, what ``cpdyn.torchrun`` imports and calls."""
    if "." in entry.__qualname__ or entry.__module__ == "__main__":
        raise ValueError(f"{entry!r}: a torchrun entry is a module-level function of an importable module")
    return f"{entry.__module__}:{entry.__qualname__}"


def launch(entry: Callable, cfg, paths: dict, nproc: int, job_path: str | Path) -> None:
    """Run ``entry(job, device)`` under ``torchrun --nproc_per_node nproc`` (from a stage's ``run_stage``): the job
    holds ``cfg``, the stage's config (``cpdyn.config``), and ``paths``, the folders its training takes."""
    import dataclasses
    import subprocess
    import sys

    from cpdyn import torchrun  # what each process runs (its code is in the launching stage's deps)
    from cpdyn.atomic import write_json
    from cpdyn.errors import CpdynError

    job = {"entry": entry_name(entry), "config": dataclasses.asdict(cfg), "paths": paths}
    Path(job_path).parent.mkdir(parents=True, exist_ok=True)
    write_json(job_path, json.loads(json.dumps(job, default=str)))
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", str(nproc)]
    cmd += ["-m", torchrun.__name__, "--job", str(job_path)]
    run = subprocess.run(cmd, stdout=sys.__stderr__, stderr=sys.__stderr__)
    if run.returncode != 0:
        raise CpdynError(
            f"torchrun training ({job['entry']}) failed (exit {run.returncode}); its output is above. Set run.nproc "
            "to 1 in params.yaml to train in this process."
        )
