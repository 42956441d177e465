"""The study report's readers: targets met or missed by how much, and what the dynamics add, in words."""

import pandas as pd
import pytest

from cpdyn.report import dynamics_verdict, fold_table, study_targets


def _continuous(shape_acc, shape_lo, weight_acc, weight_lo, diff_ci, prior):
    base = {"chance": 1 / 3, "majority_acc": 0.4, "shape_prior_predicted_shape_acc": prior}
    return {
        "shape": {
            "continuous_acc": shape_acc,
            "continuous_ci95": [shape_lo, 0.9],
            "continuous_minus_single": 0.0,
            "continuous_minus_single_ci95": [-0.1, 0.1],
            "baselines": {"chance": 0.2, "majority_acc": 0.2},
        },
        "weight": {
            "continuous_acc": weight_acc,
            "continuous_ci95": [weight_lo, 0.9],
            "continuous_minus_single": sum(diff_ci) / 2,
            "continuous_minus_single_ci95": list(diff_ci),
            "baselines": base,
        },
    }


def test_targets_say_met_or_by_how_much_they_are_missed():
    ablation = {"selected": "alexnet-depth", "shape_val_acc": 0.65}
    table = study_targets(ablation, _continuous(0.72, 0.45, 0.70, 0.38, (0.01, 0.2), 0.5))
    assert table["met"].tolist() == ["no", "yes", "no"]
    assert table["short by (points)"].tolist() == ["5.0", "", "lower bound"]  # weight: 70 % but bound 38 <= majority 40
    table = study_targets(ablation, _continuous(0.60, 0.30, 0.66, 0.45, (0.01, 0.2), 0.5))
    assert table.loc["shape, unseen garments (continuous)", "short by (points)"] == "10.0"
    assert table.loc["weight, unseen garments (continuous)", "met"] == "yes"


def test_the_dynamics_verdict_follows_the_intervals():
    worse = dynamics_verdict(_continuous(0.4, 0.3, 0.48, 0.34, (-0.24, -0.01), 0.68))
    assert "for weight, continuous perception is worse than the single frame" in worse.lower()
    assert "does not beat" in worse and "add nothing beyond 'weight follows shape'" in worse
    better = dynamics_verdict(_continuous(0.4, 0.3, 0.85, 0.75, (0.05, 0.2), 0.68))
    assert "adds to the single frame" in better and "beats" in better and "add something beyond" in better
    assert "not distinguishable" in better  # shape's interval straddles zero


def _predictions(run, task, pairs):
    return pd.DataFrame([{"run": run, "task": task, "actual": a, "predicted": p} for a, p in pairs])


def test_the_fold_table_gives_each_folds_class_average_and_their_spread():
    light, heavy = ("light", "light"), ("heavy", "heavy")
    preds = pd.concat(
        [
            # fold 1: light 3/3, heavy 0/1 -> class average 50 (frame accuracy 75: the table is not that)
            _predictions(
                "alexnet-depth-shape+weight-fold1-stride2", "weight", [light, light, light, ("heavy", "medium")]
            ),
            # fold 2: light 1/1, heavy 2/3 -> class average 83.3 (frame accuracy 75)
            _predictions(
                "alexnet-depth-shape+weight-fold2-stride2", "weight", [light, heavy, heavy, ("heavy", "light")]
            ),
            # neither another extractor nor a learning-curve run counts
            _predictions("vgg16-depth-shape+weight-fold1-stride16", "weight", [("light", "heavy")] * 4),
            _predictions("alexnet-depth-shape+weight-fold1-drops2-stride2", "weight", [("light", "heavy")] * 4),
        ]
    )
    table = fold_table(preds, "alexnet-depth")
    assert table.loc["weight", "fold 1"] == 50.0
    assert table.loc["weight", "fold 2"] == pytest.approx(83.3)
    assert table.loc["weight", "mean ± std"] == "66.7 ± 16.7"
    one = fold_table(preds[preds["run"].str.contains("fold1")], "alexnet-depth")
    assert one.columns.tolist() == ["fold 1"]  # one fold: no spread to show
