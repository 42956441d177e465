"""Step 4's stage: every fold's dynamics models trained (``cpdyn.dynamics.train``: the paper's LSTM, and the models of
``lstm.models`` from the registry, ``cpdyn.dynamics.registry``) on its frozen extractor, the folds side by side in
worker processes on one thread each, and the stage's files. ``run_stage(cfg, paths)`` is its entry point."""

from __future__ import annotations

import dataclasses
import os

from cpdyn import stage_files as files
from cpdyn.config import LstmConfig
from cpdyn.dynamics.registry import check_models, get_model, recipe_of
from cpdyn.dynamics.train import (
    THREADS,
    check_trainers,
    mean_window_accuracy,
    save_lstm,
    torch_threads,
    train_stage,
    videos_window_probabilities,
)
from cpdyn.progress import bar
from cpdyn.training import dist_info


def write_outputs(trained: dict, cfg: LstmConfig, out_dir, plots_dir) -> dict:
    """One fold's files: per task and training seed the saved LSTM (``lstm_{task}.pt``) and the other models of
    ``lstm.models`` (the first seed's in ``out_dir``, every other's in its ``seed_dir``), the first seed's
    training curves in ``plots_dir``; returns per task the first seed's LSTM window accuracy on the unseen
    garments and the models' validation figures, and per further seed its models' validation figures."""
    from pathlib import Path

    from cpdyn.atomic import write_csv, write_json
    from cpdyn.dynamics.motion import save_motion_model

    metrics = {}
    seeds = cfg.seed_list()
    for task, r in trained.items():
        test = r.data.subset("test")
        labels = dict(zip(test.videos.video_id, test.labels(task)))
        runs = {seeds[0]: r, **r.seeds}
        for seed, run in runs.items():
            seed_cfg = dataclasses.replace(cfg, seed=seed)
            probs = videos_window_probabilities(run.lstm, r.net, task, test, cfg.window, cfg.precision, r.cache["test"])
            last = run.history.iloc[-1]
            entry = {
                "val_window_acc": round(float(last["val_acc"]), 4),
                "test_window_acc": round(mean_window_accuracy(probs, labels), 4),
                "val_mse_per_element": round(float(last["val_mse_per_element"]), 6),
            }
            folder = files.seed_dir(out_dir, seed, seeds[0])
            save_lstm(files.lstm_model(folder, task), run.lstm, task, seed_cfg, entry, run.history, r.state["spec"])
            for kind, m in run.models.items():
                kept = m.history.set_index("epoch").loc[m.epoch]
                entry[f"{kind}_val_frame_acc"] = round(float(kept["val_acc"]), 4)
                save_motion_model(
                    get_model(kind).file(folder, task),
                    m.model,
                    task,
                    m.history,
                    m.epoch,
                    recipe_of(seed_cfg, kind),
                )
                if seed == seeds[0]:
                    write_csv(Path(plots_dir) / f"{kind}_{task}.csv", m.history.round(6))
            if seed == seeds[0]:
                metrics[task] = entry
                write_csv(Path(plots_dir) / f"{task}.csv", run.history.round(6))
            else:
                metrics[task].setdefault("seeds", {})[str(seed)] = entry
    write_json(
        Path(out_dir) / files.DYNAMICS_MODELS,
        {"models": list(cfg.model_list()), "tasks": list(trained), "seeds": list(seeds)},
    )
    return metrics


def train_folds(
    cfg: LstmConfig,
    *,
    videos_csv,
    segment_dir,
    ablation_dir,
    checkpoint_dir,
    progress=True,
    device: str,
    fold_processes: int,
) -> dict[int, dict]:
    """``train_stage`` on every fold step 3 trained the selected extractor on (``folds.json``): fold -> what it
    trained, each fold's extractor and split read from its folder and its checkpoints kept in its own.

    ``fold_processes`` > 1 on the CPU: that many processes train the folds at once (``train_in_workers``), and each
    fold is then read back here from its finished checkpoints, as a resumed run, with the feature maps its worker
    computed. Under torchrun every rank trains every fold with the threads torchrun gave it."""
    folds = files.read_folds(ablation_dir)
    jobs = {
        fold: {
            "videos_csv": videos_csv,
            "segment_dir": segment_dir,
            "ablation_dir": files.fold_dir(ablation_dir, fold),
            "checkpoint_dir": files.fold_dir(checkpoint_dir, fold),
        }
        for fold in folds
    }
    if dist_info()[1] > 1:
        return {fold: train_stage(**job, cfg=cfg, progress=False, device=device) for fold, job in jobs.items()}
    from cpdyn.training import pick_device

    with torch_threads(THREADS):
        caches = [None] * len(jobs)
        if fold_processes > 1 and len(jobs) > 1 and pick_device(device).type == "cpu":
            caches = train_in_workers(cfg, list(jobs.values()), min(fold_processes, len(jobs)), progress)
        return {
            fold: train_stage(**job, cfg=cfg, progress=progress, device=device, feature_caches=cache)
            for (fold, job), cache in bar(
                zip(jobs.items(), caches, strict=True), progress, total=len(jobs), desc="folds", unit="fold"
            )
        }


def train_checkpoints(cfg: LstmConfig, job: dict) -> dict:
    """A pool worker's part: ``train_stage`` for one fold's folders (``job``), on the CPU; what it trained stays
    in the fold's checkpoints, and its feature maps (task -> split -> video -> maps) are sent back."""
    return {task: r.cache for task, r in train_stage(**job, cfg=cfg, progress=False, device="cpu").items()}


def train_in_workers(cfg: LstmConfig, jobs: list[dict], processes: int, progress) -> list[dict]:
    """Every job (``train_stage``'s folders for one fold) trained in a pool of ``processes`` processes on
    ``THREADS`` thread(s) each, into its checkpoint folder; returns each job's feature maps
    (``train_checkpoints``), in the jobs' order. The first failure is raised here."""
    from concurrent.futures import as_completed

    from cpdyn.workers import process_pool

    pool = process_pool(processes, start="spawn", torch_threads=THREADS)
    try:
        futures = [pool.submit(train_checkpoints, cfg, job) for job in jobs]
        desc = f"folds ({processes} processes)"
        for done in bar(as_completed(futures), progress, total=len(futures), desc=desc, unit="fold"):
            done.result()
        return [f.result() for f in futures]
    finally:
        pool.shutdown(cancel_futures=True)


@dataclasses.dataclass(frozen=True, kw_only=True)
class LstmPaths:
    """The stage's folders and files (``dvc.yaml`` names them; the notebook's parameters carry them)."""

    videos_csv: str | os.PathLike  # step 1's video table
    segment_dir: str | os.PathLike  # step 2's segmented videos
    ablation_dir: str | os.PathLike  # step 3's folds: each one's extractor (selected.json) and split
    checkpoint_dir: str | os.PathLike  # per-epoch checkpoints and finished models: an interrupted run resumes here
    out_dir: str | os.PathLike  # the trained models of every fold and seed, for step 5
    plots_dir: str | os.PathLike  # the training curves for dvc plots
    metrics_path: str | os.PathLike  # every fold's metrics (dvc metrics show)

    def training(self) -> dict:
        """The folders the training reads and writes (``train_folds``' arguments, what a torchrun job gets)."""
        return {k: getattr(self, k) for k in ("videos_csv", "segment_dir", "ablation_dir", "checkpoint_dir")}


def run_stage(
    cfg: LstmConfig, paths: LstmPaths, *, device: str, nproc: int, fold_processes: int, progress=True
) -> tuple[dict, dict]:
    """Step 4 on every fold: ``train_folds`` and each fold's ``write_outputs`` (in ``fold{k}/`` of the out and
    plots folders); the metrics of every fold to ``paths.metrics_path``. Returns (fold -> what ``train_stage``
    trained, the metrics). ``nproc`` > 1 (``run.nproc``): torchrun trains first (``launch.launch``), and the
    models are then found finished in the checkpoint folder. ``fold_processes``: processes that train folds at
    once (``train_folds``); every model trains and predicts on ``THREADS`` thread(s), so the metrics are the
    same for any number."""
    from pathlib import Path

    from cpdyn.atomic import write_json

    check_models(cfg.models)
    check_trainers(cfg)
    if nproc > 1:
        from cpdyn.launch import launch

        launch(torchrun_entry, cfg, paths.training(), nproc, Path(paths.checkpoint_dir) / "torchrun.json")
    with torch_threads(THREADS):
        trained = train_folds(cfg, **paths.training(), progress=progress, device=device, fold_processes=fold_processes)
        metrics = {
            f"fold{fold}": write_outputs(
                t, cfg, files.fold_dir(paths.out_dir, fold), files.fold_dir(paths.plots_dir, fold)
            )
            for fold, t in trained.items()
        }
    write_json(paths.metrics_path, metrics)
    return trained, metrics


def torchrun_entry(job: dict, device) -> None:
    """What each torchrun process runs (``cpdyn.torchrun``): every fold's models of ``job``'s config, into its
    checkpoint folder, on the threads torchrun gave the process."""
    import torch

    from cpdyn.config import build

    train_folds(build("lstm", job["config"]), **job["paths"], progress="console", device=str(device), fold_processes=1)
    torch.distributed.barrier()
