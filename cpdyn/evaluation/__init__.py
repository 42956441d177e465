"""Step 5, continuous evaluation: the moving average over the unseen garments' videos, its baselines and
the tests of the motion hypothesis.

``run_stage(cfg, paths)`` (``run``) is the stage's entry point. Its parts, by job:

* ``predict``: one fold's predictions, the frozen extractor and step 4's models over every test window,
  the frames fed as recorded, shuffled and reversed;
* ``pooling``: every statistic over the pooled folds and seeds, with garment-level intervals and baselines
  (the algorithms are ``cpdyn.continuous``);
* ``outputs``: the stage's files; ``tables``: its tables and verdicts; ``figures``: its figures.
"""

from cpdyn.evaluation.outputs import window_table, write_outputs, write_phase_tables
from cpdyn.evaluation.pooling import (
    HEADLINE_KEYS,
    Evaluation,
    headline,
    motion_tests,
    pool_folds,
    pool_seeds,
    sequences_table,
    task_summary,
)
from cpdyn.evaluation.predict import (
    ORDERS,
    TASK_OF_CLASSES,
    FoldOutcome,
    check_lstm_window,
    dynamics_outcomes,
    evaluate_fold,
    trained_seeds,
)
from cpdyn.evaluation.run import ContinuousPaths, evaluate, run_stage

__all__ = [
    "HEADLINE_KEYS",
    "ORDERS",
    "TASK_OF_CLASSES",
    "ContinuousPaths",
    "Evaluation",
    "FoldOutcome",
    "check_lstm_window",
    "dynamics_outcomes",
    "evaluate",
    "evaluate_fold",
    "headline",
    "motion_tests",
    "pool_folds",
    "pool_seeds",
    "run_stage",
    "sequences_table",
    "task_summary",
    "trained_seeds",
    "window_table",
    "write_outputs",
    "write_phase_tables",
]
