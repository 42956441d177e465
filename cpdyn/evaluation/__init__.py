"""Step 5, continuous evaluation: the moving average over the unseen garments' videos, its baselines and
the tests of the motion hypothesis.

``run.run_stage(cfg, paths)`` is the stage's entry point. Its parts, by job:

* ``predict``: one fold's predictions, the frozen extractor and step 4's models over every test window,
  the frames fed as recorded, shuffled and reversed;
* ``pooling``: every statistic over the pooled folds and seeds, with garment-level intervals and baselines
  (the algorithms are ``cpdyn.continuous``);
* ``outputs``: the stage's files; ``tables``: its tables and verdicts; ``figures``: its figures.

The package imports none of them, so that the report, which reads the tables and figures, loads no model code:
import each name from its module (``from cpdyn.evaluation.run import run_stage``).
"""
