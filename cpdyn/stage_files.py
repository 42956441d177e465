"""The name of every file a stage reads or writes, in one place.

``dvc.yaml`` gives each stage its folders (``build/import``, ``build/ablation`` ...); the names of the
files inside them are set here, and every stage, notebook, the report, the stream and the tests use
these names. The capture files are what ``cpdyn synth`` writes and ``cpdyn import`` reads.
"""

from __future__ import annotations

from pathlib import Path

# a capture session (cpdyn synth writes it; step 1 reads it)
SESSION = "session.json"  # the synth config, resolution, rate and frames per drop
CATALOGUE = "catalogue.csv"  # one row per garment: its shape, fabric, grams and weight class
DROP_TRUTH = "frames.csv"  # per frame of a simulated drop: timestamp, phase, centroid height (beside rgb/)

# step 1, capture import (build/import)
MANIFEST = "manifest.csv"  # one row per frame
VIDEOS = "videos.csv"  # one row per drop
IMPORT_SUMMARY = "import_summary.json"  # the counts, the rate and every skipped file with its reason
IMPORT_OUTPUTS = (MANIFEST, VIDEOS, IMPORT_SUMMARY)

# step 2, segmentation (build/segment): one {video_id}.npz per drop, and
SEGMENTS = "segments.csv"  # one row per frame: mask IoU, garment pixels, crop box

# step 3, ablation (build/ablation): per fold of the selected extractor a folder fold{k}/ (fold_dir) with
SELECTED = "selected.json"  # task -> the file of the extractor handed to step 4, in the same folder
SPLIT = "split.csv"  # the fold's train / val / test drops
# and, beside the fold folders,
FOLDS = "folds.json"  # {"folds": [1, 2, ...]}: the folds steps 4 and 5 run on
TEST_PREDICTIONS = "test_predictions.csv"  # every cell's probabilities for every test frame
EXTRACTOR_BY_FOLD = "extractor_by_fold.csv"  # the extractor's test accuracy and class average per fold and task
LEARNING_CURVE = "learning_curve.csv"

# step 4, dynamics (build/lstm): per fold a folder fold{k}/ with lstm_{task}.pt (lstm_model), the other
# models' {kind}_{task}.pt (motion_model), those of every further training seed in seed{s}/ (seed_dir) and
DYNAMICS_MODELS = "models.json"  # the models of lstm.models, the tasks trained and the training seeds

# step 5, continuous evaluation (build/continuous)
WINDOWS = "windows.csv"  # one row per test drop, task and window: the paper's LSTM's probabilities
SEQUENCES = "sequences.csv"  # one row per test drop and task
CONFUSIONS = "confusions.json"  # per task: the counts of the continuous decisions (actual x predicted)
DYNAMICS_FRAMES = "dynamics_frames.csv"  # per test frame: each model's probabilities, recorded and shuffled
PHASE_ACCURACY = "phase_accuracy.csv"  # per phase of the drop: single frames, LSTM windows, the decision so far
DYNAMICS_PHASE_ACCURACY = "dynamics_phase_accuracy.csv"  # per phase of the drop: each of step 4's models


def fold_dir(stage_dir: str | Path, fold: int) -> Path:
    """The folder of one leave-one-garment-out fold's files in a stage's folder (steps 3 and 4)."""
    return Path(stage_dir) / f"fold{int(fold)}"


def read_folds(ablation_dir: str | Path) -> list[int]:
    """The folds step 3 trained the selected extractor on (``folds.json``), as a ``CpdynError`` naming the
    file and the stage to rerun when it is missing or not such a list."""
    import json

    from cpdyn.errors import CpdynError

    path = Path(ablation_dir) / FOLDS
    rerun = "run the ablation stage (dvc repro ablation)"
    if not path.is_file():
        raise CpdynError(f"{path} is missing: {rerun}")
    try:
        folds = json.loads(path.read_text()).get("folds")
    except (UnicodeDecodeError, json.JSONDecodeError, AttributeError) as err:
        raise CpdynError(f"{path} is not the folds list step 3 writes ({err}): {rerun}") from None
    if not (isinstance(folds, list) and folds and all(isinstance(f, int) and f >= 1 for f in folds)):
        raise CpdynError(f"{path}: 'folds' must be a list of fold numbers, got {folds!r}: {rerun}")
    return folds


def read_selected(fold_dir: str | Path) -> dict[str, str]:
    """Step 3's ``selected.json`` of one fold: task -> the file name, in ``fold_dir``, of the extractor handed to
    step 4, as a ``CpdynError`` naming the file and the stage to rerun when it is missing, not such a map, empty,
    or names a file outside its folder."""
    import json

    from cpdyn.errors import CpdynError

    selected_path = Path(fold_dir) / SELECTED
    if not selected_path.is_file():
        raise CpdynError(f"{selected_path} is missing: run the ablation stage first (dvc repro ablation)")
    try:
        selected = json.loads(selected_path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise CpdynError(
            f"{selected_path} is not valid JSON ({err}): run the ablation stage again (dvc repro ablation)"
        ) from None
    if not isinstance(selected, dict):
        raise CpdynError(
            f"{selected_path} must map each task to a model file, got a {type(selected).__name__}: run dvc repro "
            "ablation"
        )
    if not selected:
        raise CpdynError(
            f"{selected_path} names no task's model (it is empty): run the ablation stage again (dvc repro -f ablation)"
        )
    for task, name in selected.items():
        if not isinstance(name, str) or Path(name).name != name or name in ("", ".", ".."):
            raise CpdynError(
                f"{selected_path}: task {task!r} names {name!r}; it must be a file name in {Path(fold_dir)} (run "
                "dvc repro ablation)"
            )
    return selected


def segmented_video(segment_dir: str | Path, video_id: str) -> Path:
    """Step 2's masked, cropped inputs of one drop."""
    return Path(segment_dir) / f"{video_id}.npz"


def paper_table(ablation_dir: str | Path, task: str) -> Path:
    """Step 3's Table 1 (shape) or Table 2 (weight) beside the paper's."""
    return Path(ablation_dir) / f"table_{task}.csv"


def seed_dir(fold_dir: str | Path, seed: int, first_seed: int) -> Path:
    """Step 4's models of one training seed in a fold's folder: the first seed's in the folder itself (what
    the stream and the explorer load), every other's in ``seed{seed}/``."""
    return Path(fold_dir) if int(seed) == int(first_seed) else Path(fold_dir) / f"seed{int(seed)}"


def motion_model(lstm_dir: str | Path, kind: str, task: str) -> Path:
    """Step 4's ``kind`` model (sequence, motion, frame) of ``task``."""
    return Path(lstm_dir) / f"{kind}_{task}.pt"


def lstm_model(lstm_dir: str | Path, task: str) -> Path:
    """Step 4's LSTM of ``task`` (its checkpoint has the same name in the checkpoint folder)."""
    return Path(lstm_dir) / f"lstm_{task}.pt"


def confusion_plot(plots_dir: str | Path, task: str) -> Path:
    """Step 5's continuous confusion matrix of ``task`` for ``dvc plots``."""
    return Path(plots_dir) / f"confusion_{task}.json"


def early_decision_plot(plots_dir: str | Path, task: str) -> Path:
    """Step 5's accuracy against frames seen of ``task`` for ``dvc plots``."""
    return Path(plots_dir) / f"early_decision_{task}.csv"


def read_stage_json(path: str | Path, stage: str) -> dict:
    """A JSON object a stage wrote (metrics, the grid, step 5's summary), as a ``CpdynError`` naming the file and
    the stage to rerun when it is missing, cut or not an object."""
    import json

    from cpdyn.errors import CpdynError

    path = Path(path)
    rerun = f"run the {stage} stage again (dvc repro {stage})"
    if not path.is_file():
        raise CpdynError(f"{path} is missing: {rerun}")
    try:
        value = json.loads(path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise CpdynError(f"{path} is not the JSON the {stage} stage writes ({err}): {rerun}") from None
    if not isinstance(value, dict):
        raise CpdynError(f"{path} holds a {type(value).__name__}, not the object the {stage} stage writes: {rerun}")
    return value
