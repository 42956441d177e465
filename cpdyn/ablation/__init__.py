"""Step 3, backbone/modality ablation: single-frame shape and weight classification.

``run_stage(cfg, paths)`` (``run``) is the stage's entry point. Its parts, by job:

* ``grid``: the cells of ``ablation:`` (backbone x modality x task set, on the first fold), the extractor
  chosen from them on the validation garments, its runs on the other folds and the learning curve's;
* ``train``: one cell trained on its fold (``train_classifier``: ``train_one_epoch`` and ``evaluate`` in a
  plain epoch loop), resumable, and its predictions on the unseen garments;
* ``outputs``: Tables 1 and 2 beside the paper's (per-class accuracy, recall %, and its average), the
  grid's metrics, the selected extractor handed to step 4, the curves.
"""

from cpdyn.ablation.grid import (
    RunSpec,
    ablation_grid,
    candidate_cells,
    choose_extractor,
    fold_runs,
    is_selected,
    parse_folds,
    parse_learning_curve,
    parse_select,
    plan,
    selected_row,
    untested_garments,
)
from cpdyn.ablation.outputs import (
    PAPER_TABLES,
    StageOutputs,
    backbone_title,
    headline_metrics,
    learning_curve_table,
    paper_table,
    save_model,
    save_selected,
    selected_confusions,
    summary_metrics,
    task_histories,
    write_outputs,
)
from cpdyn.ablation.run import AblationPaths, run_stage
from cpdyn.ablation.train import (
    RunResult,
    confusion_from_predictions,
    evaluate,
    frame_loss,
    frame_predictions,
    make_optimiser,
    predict_frames,
    run_config,
    train_cells,
    train_classifier,
    train_one_epoch,
    training_subset,
)
from cpdyn.config import TrainConfig

__all__ = [
    "backbone_title",
    "PAPER_TABLES",
    "AblationPaths",
    "RunResult",
    "RunSpec",
    "confusion_from_predictions",
    "frame_loss",
    "headline_metrics",
    "save_model",
    "StageOutputs",
    "TrainConfig",
    "ablation_grid",
    "candidate_cells",
    "choose_extractor",
    "fold_runs",
    "parse_select",
    "evaluate",
    "frame_predictions",
    "is_selected",
    "learning_curve_table",
    "make_optimiser",
    "paper_table",
    "parse_folds",
    "untested_garments",
    "parse_learning_curve",
    "plan",
    "predict_frames",
    "run_config",
    "run_stage",
    "save_selected",
    "selected_confusions",
    "selected_row",
    "summary_metrics",
    "task_histories",
    "train_cells",
    "train_classifier",
    "train_one_epoch",
    "training_subset",
    "write_outputs",
]
