"""The torchrun launch of a training stage: ``run.nproc`` processes of ``python -m cpdyn.torchrun``, which train
the stage's runs into its checkpoint folder; the stage then finds them finished, as it resumes an interrupted
run. Steps 3 and 4 call ``launch`` from their ``run_stage``; the processes' side is ``cpdyn.torchrun``."""

from __future__ import annotations

import json
from pathlib import Path


def launch(stage: str, cfg, paths: dict, nproc: int, job_path: str | Path) -> None:
    """Run ``stage``'s training under ``torchrun --nproc_per_node nproc`` (from a stage's ``run_stage``): ``cfg`` is
    the stage's config (``cpdyn.config``), ``paths`` the folders its training function takes."""
    import dataclasses
    import subprocess
    import sys

    from cpdyn import torchrun  # what each process runs (imported here so that a stage's code deps show it)
    from cpdyn.errors import CpdynError

    Path(job_path).parent.mkdir(parents=True, exist_ok=True)
    Path(job_path).write_text(json.dumps({"config": dataclasses.asdict(cfg), "paths": paths}, default=str))
    cmd = [
        sys.executable,
        "-m",
        "torch.distributed.run",
        "--standalone",
        "--nproc_per_node",
        str(nproc),
        "-m",
        torchrun.__name__,
        stage,
        "--config",
        str(job_path),
    ]
    run = subprocess.run(cmd, stdout=sys.__stderr__, stderr=sys.__stderr__)
    if run.returncode != 0:
        raise CpdynError(
            f"torchrun {stage} training failed (exit {run.returncode}); its output is above. Set run.nproc to 1 "
            "in params.yaml to train in this process."
        )
