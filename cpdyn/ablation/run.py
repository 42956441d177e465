"""Step 3's run: the grid planned once from ``ablation:``, every cell trained (or resumed), the learning
curve, and the stage's files. ``run_stage(cfg, paths)`` is the stage's one entry point."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from cpdyn.ablation.grid import plan
from cpdyn.ablation.outputs import StageOutputs, write_outputs
from cpdyn.ablation.train import train_cells
from cpdyn.config import AblationConfig
from cpdyn.frames import garment_numbers


@dataclass(frozen=True, kw_only=True)
class AblationPaths:
    """The stage's folders and files (``dvc.yaml`` names them; the notebook's parameters carry them)."""

    videos_csv: str | Path  # step 1's video table
    segment_dir: str | Path  # step 2's segmented videos
    checkpoint_dir: str | Path  # per-epoch checkpoints and finished cells: an interrupted run resumes here
    out_dir: str | Path  # the selected extractor for step 4, the split, the tables
    plots_dir: str | Path  # the training curves for dvc plots
    metrics_path: str | Path  # the headline numbers (dvc metrics show)
    grid_path: str | Path  # every cell of the grid

    def training(self) -> dict:
        """The folders the training reads and writes (what a torchrun job gets)."""
        return {"videos_csv": self.videos_csv, "segment_dir": self.segment_dir, "checkpoint_dir": self.checkpoint_dir}


def run_stage(cfg: AblationConfig, paths: AblationPaths, *, device: str, nproc: int, progress=True) -> StageOutputs:
    """Train (or resume) every cell of the grid, the chosen extractor on every fold and the learning curve's
    runs (``train_cells``), and write every file of the stage. ``nproc`` > 1 (``run.nproc``): torchrun trains
    them first in that many processes (``launch.launch``), into the checkpoint folder, where they are then
    found finished."""
    grid_plan = plan(cfg, garment_numbers(paths.videos_csv))
    if nproc > 1:
        from cpdyn.launch import launch

        launch(torchrun_entry, cfg, paths.training(), nproc, Path(paths.checkpoint_dir) / "torchrun.json")
    grid, extractor, selected, curve, candidates = train_cells(
        cfg, grid_plan, **paths.training(), progress=progress, device=device
    )
    return write_outputs(
        cfg,
        grid_plan,
        grid,
        extractor,
        curve,
        selected=selected,
        candidates=candidates,
        videos_csv=paths.videos_csv,
        out_dir=paths.out_dir,
        plots_dir=paths.plots_dir,
        metrics_path=paths.metrics_path,
        grid_path=paths.grid_path,
    )


def torchrun_entry(job: dict, device) -> None:
    """What each torchrun process runs (``cpdyn.torchrun``): the grid's training of ``job``'s config, into its
    checkpoint folder."""
    from cpdyn.config import build

    cfg = build("ablation", job["config"])
    train_cells(
        cfg,
        plan(cfg, garment_numbers(job["paths"]["videos_csv"])),
        **job["paths"],
        progress="console",
        device=str(device),
    )
