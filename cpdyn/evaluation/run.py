"""Step 5's entry point: ``run_stage`` evaluates every fold's unseen garments and writes the stage's files."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from cpdyn import stage_files as files
from cpdyn.config import ContinuousConfig, ReportConfig
from cpdyn.evaluation.outputs import write_outputs, write_phase_tables, write_verdicts
from cpdyn.evaluation.pooling import Evaluation, pool_folds, pool_seeds, seed_ensembles
from cpdyn.evaluation.predict import evaluate_fold
from cpdyn.progress import bar
from cpdyn.stage_files import read_stage_json
from cpdyn.tables import read_stage_table


def evaluate(
    cfg: ContinuousConfig, videos_csv, segment_dir, ablation_dir, lstm_dir, *, device: str, progress=True
) -> Evaluation:
    """Continuous perception of every test video of every fold step 3 trained the selected extractor on
    (each fold's own extractor and step 4's models of that fold, for every training seed step 4 ran), against
    the single-frame network. Every figure pools the folds' unseen garments, its intervals resampling
    garments; ``fold_summaries`` gives each fold's own. The summaries, each fold's and the baselines pool every
    training seed (``pooling.summaries_over_seeds``: seed means, intervals over garments and seeds), as the
    accuracy by windows and the tests of the motion hypothesis (``dynamics``, ``pool_seeds``) do; the sequence
    table, the window probabilities and the confusions are the first seed's, one decision per test sequence."""
    folds = files.read_folds(ablation_dir)
    frame_pred = read_stage_table(Path(ablation_dir) / files.TEST_PREDICTIONS, "ablation", ("video_id", "task"))
    by_fold = [
        evaluate_fold(
            cfg,
            fold,
            videos_csv=videos_csv,
            segment_dir=segment_dir,
            ablation_dir=files.fold_dir(ablation_dir, fold),
            lstm_dir=files.fold_dir(lstm_dir, fold),
            frame_pred=frame_pred,
            device=device,
        )
        for fold in bar(folds, progress, desc="folds", unit="fold")
    ]
    seeds = list(by_fold[0])
    by_seed = {seed: [parts[seed] for parts in by_fold] for seed in seeds}
    ev = pool_folds(by_seed, cfg)
    ev.dynamics = pool_seeds(by_seed, cfg)
    for task, kinds in seed_ensembles(by_seed, cfg).items():  # beside each model's seed mean
        for kind, ensemble in kinds.items():
            ev.dynamics[task][kind]["seed_ensemble"] = ensemble
    ev.seeds = seeds
    return ev


@dataclass(frozen=True, kw_only=True)
class ContinuousPaths:
    """The stage's folders and files (``dvc.yaml`` names them; the notebook's parameters carry them)."""

    videos_csv: str | os.PathLike  # step 1's video table
    manifest_csv: str | os.PathLike  # step 1's frame table: the phase of the drop of each simulated frame
    segment_dir: str | os.PathLike  # step 2's segmented videos
    ablation_dir: str | os.PathLike  # step 3's folds: extractors, splits, single-frame test predictions
    lstm_dir: str | os.PathLike  # step 4's models of every fold and seed
    out_dir: str | os.PathLike  # windows, sequences, the models' beliefs, the per-phase tables
    plots_dir: str | os.PathLike  # confusion and early-decision plots for dvc plots
    metrics_path: str | os.PathLike  # the headline numbers (dvc metrics show)
    summary_path: str | os.PathLike  # every number of the evaluation, baselines and intervals
    dynamics_path: str | os.PathLike  # the tests of the motion hypothesis, per task and model
    ablation_metrics_path: str | os.PathLike  # step 3's metrics: the validation shape accuracy a target holds
    verdicts_path: str | os.PathLike  # the verdicts: the motion's, the continuous decision's, the targets'


def run_stage(
    cfg: ContinuousConfig, paths: ContinuousPaths, *, targets: ReportConfig, device: str, progress=True
) -> Evaluation:
    """Step 5: ``evaluate`` every test video of step 3's split, ``write_outputs``, the accuracy in each phase of
    the drop (``write_phase_tables``) and the verdicts, the study's ``targets`` (``report:``) among them
    (``write_verdicts``)."""
    p = paths
    ev = evaluate(cfg, p.videos_csv, p.segment_dir, p.ablation_dir, p.lstm_dir, device=device, progress=progress)
    write_outputs(ev, cfg.window, p.out_dir, p.plots_dir, p.metrics_path, p.summary_path, p.dynamics_path)
    write_phase_tables(cfg, p.manifest_csv, p.ablation_dir, p.out_dir)
    ev.verdicts = write_verdicts(ev, read_stage_json(p.ablation_metrics_path, "ablation"), targets, p.verdicts_path)
    return ev
