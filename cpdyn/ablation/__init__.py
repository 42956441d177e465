"""Step 3, backbone/modality ablation: single-frame shape and weight classification.

``run.run_stage(cfg, paths)`` is the stage's entry point. Its parts, by job:

* ``grid``: the cells of ``ablation:`` (backbone x modality x task set, on the first fold), the extractor
  chosen from them on the validation garments, its runs on the other folds and the learning curve's;
* ``train``: one cell trained on its fold (``train_classifier``: ``train_one_epoch`` and ``evaluate`` in a
  plain epoch loop), resumable, and its predictions on the unseen garments;
* ``outputs``: Tables 1 and 2 beside the paper's (per-class accuracy, recall %, and its average), the
  grid's metrics, the selected extractor handed to step 4, the curves;
* ``figures``: the learning curve.

The package imports none of them, so that reading its figures (the report) loads no training code: import
each name from its module (``from cpdyn.ablation.run import run_stage``).
"""
