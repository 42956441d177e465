"""The study report's readers: targets met or missed by how much, and what the dynamics add, in words."""

import json

import numpy as np
import pandas as pd
import pytest

from cpdyn import config
from cpdyn.ablation.outputs import extractor_by_fold, headline_metrics
from cpdyn.ablation.train import RunResult
from cpdyn.continuous import decision_after, phase_accuracy, sequence_decision
from cpdyn.evaluation import tables
from cpdyn.evaluation import verdicts as decide
from cpdyn.evaluation.tables import motion_table, phase_summary, phase_table, seed_sentence, seed_table
from cpdyn.labels import TASK_CLASSES
from cpdyn.metrics import ConfusionCounts
from cpdyn.phases import continuous_predictions, frame_phases, selected_frame_predictions, window_predictions
from cpdyn.report.pages import grid_text
from cpdyn.spread import fold_table
from tests.conftest import REPO
from tests.recipes import run_spec

TARGETS = config.load("report", REPO / "params.yaml")  # the study's targets


def study_targets(ablation: dict, continuous: dict, targets) -> pd.DataFrame:
    """The targets as step 5 decides them and the report words them."""
    return tables.study_targets(decide.target_verdicts(ablation["shape_val_acc"], continuous, targets))


def dynamics_verdict(continuous: dict) -> str:
    return tables.dynamics_verdict(continuous, {t: decide.continuous_verdict(s) for t, s in continuous.items()})


def motion_verdict(dynamics: dict) -> str:
    return tables.motion_verdict(dynamics, decide.motion_verdicts(dynamics))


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
    table = study_targets(ablation, _continuous(0.72, 0.45, 0.70, 0.38, (0.01, 0.2), 0.5), TARGETS)
    assert table["met"].tolist() == ["no", "yes", "no"]
    assert table["short by (points)"].tolist() == ["5.0", "", "lower bound"]  # weight: 70 % but bound 38 <= majority 40
    table = study_targets(ablation, _continuous(0.60, 0.30, 0.66, 0.45, (0.01, 0.2), 0.5), TARGETS)
    assert table.loc["shape, unseen garments (continuous)", "short by (points)"] == "10.0"
    assert table.loc["weight, unseen garments (continuous)", "met"] == "yes"


def test_the_dynamics_verdict_follows_the_intervals():
    worse = _continuous(0.4, 0.3, 0.48, 0.34, (-0.24, -0.01), 0.68)
    assert {t: decide.continuous_verdict(s) for t, s in worse.items()} == {
        "shape": {"vs_single": "neither"},
        "weight": {"vs_single": "below", "beats_shape_prior": False},
    }
    better = _continuous(0.4, 0.3, 0.85, 0.75, (0.05, 0.2), 0.68)
    assert decide.continuous_verdict(better["weight"]) == {"vs_single": "above", "beats_shape_prior": True}
    on_the_prior = _continuous(0.4, 0.3, 0.85, 0.68, (0.05, 0.2), 0.68)  # a lower bound at the prior does not beat it
    assert decide.continuous_verdict(on_the_prior["weight"])["beats_shape_prior"] is False


def test_the_dynamics_verdict_words_each_side_of_zero_and_the_shape_prior():
    """The one wording test of ``dynamics_verdict``: each verdict reaches the reader as its own phrase."""
    worse = dynamics_verdict(_continuous(0.4, 0.3, 0.48, 0.34, (-0.24, -0.01), 0.68)).lower()
    better = dynamics_verdict(_continuous(0.4, 0.3, 0.85, 0.75, (0.05, 0.2), 0.68)).lower()
    assert "worse than the single frame" in worse and "not distinguishable" in better
    assert "adds to the single frame" in better and "add nothing beyond 'weight follows shape'" in worse


def test_the_verdict_says_whether_the_lstm_beats_averaging_single_frames():
    m = _continuous(0.6, 0.45, 0.5, 0.4, (-0.1, 0.1), 0.68)
    m["shape"].update(frame_ma_acc=0.62, continuous_minus_frame_ma=-0.02, continuous_minus_frame_ma_ci95=[-0.1, 0.06])
    m["weight"].update(frame_ma_acc=0.3, continuous_minus_frame_ma=0.2, continuous_minus_frame_ma_ci95=[0.08, 0.3])
    assert decide.continuous_verdict(m["shape"])["vs_frame_ma"] == "neither"
    assert decide.continuous_verdict(m["weight"])["vs_frame_ma"] == "above"
    words = dynamics_verdict(m)  # and its numbers reach the sentence
    assert "(no LSTM: 62 %)" in words and "(no LSTM: 30 %)" in words and "+20.0 points" in words
    m["weight"].update(continuous_minus_frame_ma=-0.1, continuous_minus_frame_ma_ci95=[-0.18, -0.02])
    assert decide.continuous_verdict(m["weight"])["vs_frame_ma"] == "below"
    assert "-10.0 points" in dynamics_verdict(m)


def _run(backbone, task, pairs, fold=1, train_drops=0):
    spec = run_spec(backbone, "depth", (task,), fold=fold, train_drops=train_drops)
    cm = ConfusionCounts(TASK_CLASSES[task]).add([a for a, _ in pairs], [p for _, p in pairs])
    return RunResult(spec, pd.DataFrame(), pd.DataFrame(), {task: cm})


def test_the_fold_table_gives_each_folds_class_average_and_their_spread():
    light, heavy = ("light", "light"), ("heavy", "heavy")
    results = [
        _run("alexnet", "weight", [light, light, light, ("heavy", "medium")]),  # class average 50 (frames: 75)
        _run("alexnet", "weight", [light, heavy, heavy, ("heavy", "light")], fold=2),  # 83.3 (frames: 75)
        _run("vgg16", "weight", [("light", "heavy")] * 4),  # another cell
        _run("alexnet", "weight", [("light", "heavy")] * 4, train_drops=2),  # a learning-curve run
    ]
    by_fold = extractor_by_fold(results[::-1], "alexnet", "depth")  # step 3's table, in the order of the folds
    assert by_fold[["task", "fold"]].values.tolist() == [["weight", 1], ["weight", 2]]
    assert by_fold["class_avg_acc"].tolist() == pytest.approx([50.0, 250 / 3])
    assert by_fold["frame_acc"].tolist() == [0.75, 0.75]  # what dvc metrics show prints per fold
    head = headline_metrics({"alexnet-depth": {}}, "alexnet-depth", [2, 1], by_fold)
    assert head == {"selected": "alexnet-depth", "folds": [2, 1]}  # no task's summary, no per-fold figure
    summary = {"weight": {"frame_acc": 0.75, "class_avg_acc": 0.667, "val_acc": 0.5}}
    head = headline_metrics({"alexnet-depth": summary}, "alexnet-depth", [2, 1], by_fold)
    assert head["weight_test_acc_by_fold"] == {"2": 0.75, "1": 0.75} and list(head["weight_test_acc_by_fold"]) == [
        "2",
        "1",
    ]
    table = fold_table(by_fold)
    assert table.loc["weight", "fold 1"] == "50.0"
    assert table.loc["weight", "fold 2"] == "83.3"
    # from the unrounded accuracies; the spread is the folds' sample standard deviation
    assert table.loc["weight", "mean ± sd"] == f"66.7 ± {np.std([50, 250 / 3], ddof=1):.1f}"
    # rounded as the report's other tables round (38.15 is stored as 38.1499...; numpy's round says 38.2)
    tie = pd.DataFrame({"task": ["shape"], "fold": [3], "class_avg_acc": [38.15]})
    assert fold_table(tie).loc["shape", "fold 3"] == "38.1" == f"{38.15:.1f}"
    one = fold_table(by_fold[by_fold["fold"] == 1])
    assert one.columns.tolist() == ["fold 1"]  # one fold: no spread to show


def _phase_predictions(task, video, outcomes, right=None):
    """Rows of video_id, frame_index, task, actual, predicted: outcomes are 1 (right) or 0 (wrong) per frame."""
    right, wrong = right or {"shape": "pant", "weight": "light"}[task], {"shape": "shirt", "weight": "heavy"}[task]
    return pd.DataFrame(
        {
            "video_id": video,
            "frame_index": range(len(outcomes)),
            "task": task,
            "actual": right,
            "predicted": [right if o else wrong for o in outcomes],
        }
    )


def test_phase_accuracy_averages_each_videos_accuracy_per_phase():
    manifest = pd.DataFrame(
        {
            "video_id": ["v1"] * 4 + ["v2"] * 4,
            "frame": [4, 3, 2, 1] * 2,  # out of order: positions follow the frame number
            "phase": ["settled", "fall", "lift", "approach"] * 2,
        }
    )
    phases = frame_phases(manifest)
    assert phases[phases.video_id == "v1"].phase.tolist() == ["approach", "lift", "fall", "settled"]
    single = pd.concat(
        [_phase_predictions("shape", "v1", [1, 1, 0, 0]), _phase_predictions("shape", "v2", [1, 0, 0, 1], "towel")]
    )
    table = phase_accuracy({"single": single}, phases, n_boot=200, seed=0).set_index("phase")
    assert table.index.tolist() == ["approach", "lift", "fall", "settled"]  # the drop's order
    assert table.loc["approach", "accuracy"] == 100.0 and table.loc["lift", "accuracy"] == 50.0
    assert table.loc["settled", "accuracy"] == 50.0 and table.loc["settled", "videos"] == 2
    assert table.loc["lift", "ci_low"] == 0.0 and table.loc["lift", "ci_high"] == 100.0  # one video right, one wrong
    assert (table["chance"] == 50.0).all()  # over the classes the data has: pant, and towel (v2)
    windows = single.assign(predicted="sweater")  # always wrong
    wide = phase_table(phase_accuracy({"single": single, "window": windows}, phases, n_boot=200, seed=0))
    assert wide.loc["approach", ("shape", "single")] == "100 [100, 100]"
    assert wide.loc["approach", ("shape", "window")] == "0 [0, 0]"
    assert wide.columns.tolist() == [("", "frames"), ("shape", "single"), ("shape", "window")]
    words = phase_summary(phase_accuracy({"single": single, "window": windows}, phases, n_boot=200, seed=0))
    assert "best in the **approach** phase (100 %)" in words and "worst in the **fall** phase (0 %" in words
    assert "window is not clearly better in any phase (fall: 0 % against 0 %)" in words
    better = phase_summary(phase_accuracy({"window": windows, "single": single}, phases, n_boot=200, seed=0))
    assert "single is clearly better in: approach." in better
    assert frame_phases(manifest.drop(columns="phase")).empty  # the published release: no phases
    assert frame_phases(manifest.assign(phase="")).empty


def test_lstm_windows_are_placed_at_the_last_frame_they_saw():
    windows = pd.DataFrame(
        {
            "task": "weight",
            "video_id": "v1",
            "window": [1, 2],
            "last_frame": [3, 4],  # a window of 3 frames: frames 1-3, then 2-4
            "p_light": [0.7, 0.2],
            "p_medium": [0.2, 0.2],
            "p_heavy": [0.1, 0.6],
        }
    )
    sequences = pd.DataFrame({"task": ["weight"], "video_id": ["v1"], "actual": ["light"]})
    pred = window_predictions(windows, sequences)
    assert pred.frame_index.tolist() == [2, 3] and pred.predicted.tolist() == ["light", "heavy"]
    assert (pred.actual == "light").all()


def test_continuous_predictions_are_the_decision_so_far_and_end_at_the_sequence_decision():
    probs = np.array([[0.9, 0.05, 0.05]] + [[0.0, 0.1, 0.9]] * 4)
    windows = pd.DataFrame(
        {
            "task": "weight",
            "video_id": "v1",
            "window": [5, 4, 3, 2, 1],  # out of order: placed by the last frame they saw
            "last_frame": [7, 6, 5, 4, 3],
            **{f"p_{c}": probs[::-1, i] for i, c in enumerate(["light", "medium", "heavy"])},
        }
    )
    sequences = pd.DataFrame({"task": ["weight"], "video_id": ["v1"], "actual": ["heavy"]})
    pred = continuous_predictions(windows, sequences)
    assert pred.frame_index.tolist() == [2, 3, 4, 5, 6]
    # the mean of MA_1..MA_n: light .90, .68, .55, .47, .41 against heavy .05, .26, .38, .46, .51
    assert pred.predicted.tolist() == ["light"] * 4 + ["heavy"]
    classes = np.array(["light", "medium", "heavy"])
    assert pred.predicted.tolist() == [classes[decision_after(probs, n)] for n in range(1, 6)]
    assert pred.predicted.iloc[-1] == classes[sequence_decision(probs)]
    assert (pred.actual == "heavy").all()
    # a window on its own says heavy from the second window on
    assert window_predictions(windows, sequences).sort_values("frame_index").predicted.tolist()[1] == "heavy"


def test_selected_frame_predictions_keep_the_selected_checkpoint_of_each_task_and_fold(tmp_path):
    (tmp_path / "folds.json").write_text(json.dumps({"folds": [1, 2]}))
    for fold in (1, 2):
        (tmp_path / f"fold{fold}").mkdir()
        selected = {"shape": f"a-shape-{fold}.pt", "weight": f"b-weight-{fold}.pt"}
        (tmp_path / f"fold{fold}" / "selected.json").write_text(json.dumps(selected))
    runs = ["a-shape-1", "a-shape-1", "b-weight-1", "b-weight-1", "a-shape-2", "b-weight-3"]
    rows = pd.DataFrame({"run": runs, "task": ["shape", "weight", "weight", "shape", "shape", "weight"]})
    rows.to_csv(tmp_path / "test_predictions.csv", index=False)
    kept = selected_frame_predictions(tmp_path)
    assert list(zip(kept.run, kept.task)) == [("a-shape-1", "shape"), ("b-weight-1", "weight"), ("a-shape-2", "shape")]


def _motion(acc, gain, gain_ci, lost, lost_ci):
    return {
        "continuous_acc": acc,
        "continuous_ci95": [acc - 0.1, acc + 0.1],
        "minus_frame_ma": gain,
        "minus_frame_ma_ci95": gain_ci,
        "shuffled_acc": acc - lost,
        "minus_shuffled": lost,
        "minus_shuffled_ci95": lost_ci,
        "reversed_acc": acc,
        "minus_reversed": 0.0,
        "minus_reversed_ci95": [-0.05, 0.05],
        "beats_frame_ma": gain_ci[0] > 0,
        "reads_order": lost_ci[0] > 0,
    }


def test_the_motion_verdict_needs_one_model_to_beat_averaging_and_read_order():
    none = {
        "shape": {"paper": _motion(0.5, -0.1, [-0.2, 0.0], 0.0, [-0.02, 0.02])},
        "weight": {"sequence": _motion(0.6, 0.05, [-0.05, 0.15], 0.1, [0.02, 0.2])},
    }
    verdict = decide.motion_verdicts(none)
    assert verdict["motion_tells"] == []
    assert (
        verdict["motion"]["weight"]["reads_order"] == ["sequence"]
        and verdict["motion"]["weight"]["beats_frame_ma"] == []
    )
    told = {"weight": {"sequence": _motion(0.8, 0.2, [0.05, 0.35], 0.3, [0.1, 0.5])}}
    assert decide.motion_verdicts(told)["motion_tells"] == ["weight"]
    assert decide.motion_verdicts(told)["motion"]["weight"]["shows_motion"] == ["sequence"]
    # with the frame readout in the run, beating averaging and reading order is not enough: the motion model
    # must also beat the same model without its change inputs
    readout = _motion(0.78, 0.18, [0.03, 0.33], 0.0, [-0.02, 0.02])
    motion = {**_motion(0.8, 0.2, [0.05, 0.35], 0.3, [0.1, 0.5]), "minus_readout": 0.02}
    explained = {
        "shape": {"motion": {**motion, "minus_readout_ci95": [-0.05, 0.09], "beats_readout": False}, "frame": readout}
    }
    shape = decide.motion_verdicts(explained)["motion"]["shape"]
    assert shape["control"] == "frame" and shape["readout_explains"] == ["motion"] and not shape["tells"]
    beyond = {
        "shape": {
            "motion": {**motion, "minus_readout": 0.15, "minus_readout_ci95": [0.04, 0.26], "beats_readout": True},
            "frame": readout,
        }
    }
    assert decide.motion_verdicts(beyond)["motion"]["shape"]["shows_motion"] == ["motion"]
    assert motion_table(beyond).loc[("shape", "motion input (features and their change)"), "− frame readout"] == (
        "+15.0 [+4, +26]"
    )
    # the readout itself sees no change between frames: even when it beats averaging and loses under shuffled
    # time (a moving window over a shuffled video), it is the control, not a model that reads the motion
    lucky = {"shape": {"frame": _motion(0.8, 0.2, [0.05, 0.35], 0.1, [0.02, 0.2])}}
    assert decide.motion_verdicts(lucky)["motion_tells"] == []
    table = motion_table(none)
    assert table.loc[("weight", "sequence classifier (GRU)"), "lost when shuffled"] == "+10.0 [+2, +20]"
    assert table.loc[("shape", "paper's LSTM (next feature map)"), "continuous (MA)"] == "50.0 [40, 60]"


def test_the_motion_verdict_words_what_was_decided():
    """The one wording test of ``motion_verdict``: shown, not shown, and the readout's gain each in its phrase."""
    told = {"weight": {"sequence": _motion(0.8, 0.2, [0.05, 0.35], 0.3, [0.1, 0.5])}}
    none = {"weight": {"sequence": _motion(0.6, 0.05, [-0.05, 0.15], 0.1, [0.02, 0.2])}}
    readout = _motion(0.78, 0.18, [0.03, 0.33], 0.0, [-0.02, 0.02])
    motion = {**_motion(0.8, 0.2, [0.05, 0.35], 0.3, [0.1, 0.5]), "minus_readout": 0.02}
    explained = {
        "shape": {"motion": {**motion, "minus_readout_ci95": [-0.05, 0.09], "beats_readout": False}, "frame": readout}
    }
    assert "Verdict: the motion tells for weight" in motion_verdict(told)
    assert "Verdict: not shown here" in motion_verdict(none) and "-5.0 points" in motion_verdict(none)
    assert "the gain is the readout's, not the motion's" in motion_verdict(explained)


def test_the_motion_claims_are_retested_with_intervals_widened_for_the_pooled_garments():
    # weight: the GRU beats averaging by +20 [+5, +35] and reads the order, +30 [+10, +50]; shape: it reads the
    # order by +10 [+2, +20] only: widened for 20 garments (x1.10) every claim still holds, for 5 (x1.58) none does
    dynamics = {
        "weight": {"sequence": _motion(0.8, 0.2, [0.05, 0.35], 0.3, [0.1, 0.5])},
        "shape": {"sequence": _motion(0.6, 0.05, [-0.05, 0.15], 0.1, [0.02, 0.2])},
    }
    verdict = decide.motion_verdicts(dynamics)
    assert "widened" not in tables.motion_verdict(dynamics, verdict)  # no garments given: no retest
    pooled = tables.motion_verdict(dynamics, verdict, garments=20)
    assert pooled.endswith(
        "With every interval widened for the 20 unseen garments (×1.10, the small-sample correction), these claims "
        "still hold: the sequence classifier (GRU) beats the frames' moving average (weight), the sequence "
        "classifier (GRU) reads the frames' order (weight), the sequence classifier (GRU) reads the frames' order "
        "(shape)."
    )
    few = tables.motion_verdict(dynamics, verdict, garments=5)
    assert (
        "none of them holds: " in few
        and "the sequence classifier (GRU) reads the frames' order (shape) (+10.0 [-3, 26])" in few
    )
    none = {"shape": {"sequence": _motion(0.5, 0.0, [-0.1, 0.1], 0.0, [-0.05, 0.05])}}
    assert "widened" not in tables.motion_verdict(none, decide.motion_verdicts(none), garments=20)  # no claims
    assert tables.pooled_garments({"shape": {"garments": 20}, "weight": {"garments": 20}}) == 20


def test_the_per_fold_table_gives_each_fold_and_the_pooled_row():
    from cpdyn.evaluation.tables import per_fold_table

    def summary(garments, sequences, acc):
        return {
            "garments": garments,
            "sequences": sequences,
            "single_frame_acc": 0.4,
            "frame_ma_acc": 0.5,
            "continuous_acc": acc,
            "continuous_ci95": [acc - 0.1, acc + 0.1],
            "continuous_minus_frame_ma": acc - 0.5,
        }

    continuous = {"shape": {**summary(10, 100, 0.55), "folds": {"1": summary(5, 50, 0.6), "2": summary(5, 50, 0.5)}}}
    table = per_fold_table(continuous)
    assert list(table.index) == [("shape", "1"), ("shape", "2"), ("shape", "pooled")]
    assert table.loc[("shape", "pooled"), "garments"] == 10 and table.loc[("shape", "1"), "continuous (MA)"] == "60.0"
    assert table.loc[("shape", "2"), "continuous − frames' MA"] == "+0.0"
    assert table.loc[("shape", "1"), "95% CI"] == "[50, 70]"


def test_the_fold_caveat_says_which_figures_are_an_untouched_test():
    from cpdyn.report.pages import fold_caveat

    pooled = fold_caveat([1, 2, 3, 4])
    assert "pools folds 1, 2, 3, 4" in pooled and "every fold's row is an untouched test" in pooled
    assert "chosen on validation garments" in fold_caveat([3]) and "fold 3 only" in fold_caveat([3])
    assert "optimism" not in pooled + fold_caveat([1])


def test_the_run_names_its_machine_and_the_precision_each_stage_ran_in(tmp_path):
    import yaml

    from cpdyn import config
    from cpdyn.report.provenance import run_machine

    params = yaml.safe_load((REPO / "params.yaml").read_text())
    params["ablation"]["precision"], params["lstm"]["precision"] = "bf16", "fp32"
    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump(params))
    machine = run_machine(path)
    assert machine["precision, ablation"] == "bf16" and machine["precision, lstm"] == "fp32"
    assert machine["precision, continuous"] == config.load("continuous", path).precision == "fp32"
    import os

    import torch

    assert machine["torch"] == torch.__version__ and machine["CPU"].endswith(f", {os.cpu_count()} cores")
    assert machine["CPU kernels (torch)"] == torch.backends.cpu.get_cpu_capability()


def test_the_seed_table_gives_each_seeds_figures_their_spread_and_the_every_seed_verdicts():
    per_seed = {
        "42": {"continuous_acc": 0.6, "minus_frame_ma": 0.1, "minus_shuffled": 0.05, "beats_frame_ma": True},
        "43": {"continuous_acc": 0.5, "minus_frame_ma": 0.0, "minus_shuffled": 0.02, "beats_frame_ma": False},
    }
    seeds = {"seeds": [42, 43], "per_seed": per_seed, "continuous_acc_mean": 0.55, "continuous_acc_std": 0.0707}
    seeds |= {"minus_frame_ma_mean": 0.05, "minus_frame_ma_std": 0.0707, "minus_shuffled_mean": 0.035}
    seeds |= {"minus_shuffled_std": 0.0212, "beats_frame_ma_every_seed": False, "reads_order_every_seed": True}
    dynamics = {"shape": {"motion": {"continuous_acc": 0.55, "seeds": seeds}}}
    row = seed_table(dynamics).loc[("shape", "motion input (features and their change)")]
    assert row["continuous: per seed"] == "60.0 / 50.0" and row["continuous: mean ± sd"] == "55.0 ± 7.1"
    assert row["− frames' MA: per seed"] == "10.0 / 0.0" and row["every seed: beats MA / reads order"] == "no / yes"
    assert "2 seeds (42, 43)" in seed_sentence(dynamics) and "seed-pooled paired interval" in seed_sentence(dynamics)
    one = {"shape": {"motion": {"seeds": {**seeds, "seeds": [42]}}}}
    assert seed_table(one).empty and "one seed" in seed_sentence(one)


def test_the_missed_verdict_never_names_the_frame_readout_as_reading_the_order():
    def m(lo_ma, lo_shuffled):
        return {
            "minus_frame_ma": lo_ma + 0.05,
            "minus_frame_ma_ci95": [lo_ma, lo_ma + 0.1],
            "minus_shuffled": lo_shuffled + 0.05,
            "minus_shuffled_ci95": [lo_shuffled, lo_shuffled + 0.1],
            "beats_frame_ma": False,
            "reads_order": False,
        }

    text = motion_verdict({"shape": {"motion": m(-0.04, -0.003), "frame": m(-0.05, 0.0)}})
    assert "under shuffled time -0.3 (motion input" in text and "+0.0 (frame readout" not in text


def test_the_grids_claims_are_retested_with_intervals_widened_for_few_garments():
    from cpdyn.report.pages import comparison_sentence

    cell = {"class_avg_acc": 0.5, "class_avg_acc_sd": 0.02, "class_avg_ci95": [0.3, 0.7]}
    strong = {"a": "alexnet-depth", "b": "alexnet-rgb", "diff": 0.3, "ci95": [0.2, 0.4], "verdict": "alexnet-depth"}
    weak = {"a": "alexnet-depth", "b": "vgg16-rgb", "diff": 0.1, "ci95": [0.01, 0.2], "verdict": "alexnet-depth"}
    tie = {"a": "alexnet-depth", "b": "vgg16-depth", "diff": 0.05, "ci95": [-0.02, 0.1], "verdict": "tie"}
    decided = {"leader": "alexnet-depth", "leader_vs_others": [strong, weak, tie], "depth_vs_rgb": [strong]}
    cells = {"alexnet-depth": cell}
    plain = comparison_sentence("shape", decided, cells)
    assert "it beats alexnet-rgb, vgg16-rgb" in plain and "widened" not in plain  # no garments: no retest
    text = comparison_sentence("shape", decided, cells, garments=5)
    # 1.58 times as wide about the estimate: +30 [+14, +46] holds, +10 [-4, +26] does not; the tie is no claim, and
    # a pair decided twice (the leader's and the modality's) is one claim
    assert text.endswith(
        "With every interval widened for the 5 unseen garments (×1.58, the small-sample correction), these claims "
        "still hold: alexnet-depth over alexnet-rgb; these no longer: alexnet-depth over vgg16-rgb (+10.0 [-4, 26])."
    )
    none = comparison_sentence("shape", {**decided, "leader_vs_others": [weak], "depth_vs_rgb": []}, cells, 5)
    assert none.endswith("none of them holds: alexnet-depth over vgg16-rgb (+10.0 [-4, 26]).")


def test_the_grid_text_words_step_3s_decisions_and_the_intervals_against_chance():
    cell = lambda shape, weight, ce: {  # noqa: E731
        t: {"class_avg_acc": v[0], "class_avg_acc_sd": 0.02, "class_avg_ci95": v[1], "val_cross_entropy": ce}
        for t, v in (("shape", shape), ("weight", weight))
    }
    pair = lambda a, b, verdict: {"a": a, "b": b, "diff": 0.1, "ci95": [0.01, 0.2], "verdict": verdict}  # noqa: E731
    grid = {
        "selected": "compact-depth",
        "folds": [1, 2, 3, 4],
        "seeds": [42, 43, 44],
        "grid": {
            "compact-depth": cell((0.42, [0.25, 0.6]), (0.5, [0.3, 0.7]), 1.2),
            "vgg16-rgb": cell((0.2, [0.2, 0.2]), (0.3333, [0.3333, 0.3333]), 1.5),
            "alexnet-depth": cell((0.3, [0.1, 0.5]), (0.55, [0.4, 0.7]), 1.3),
        },
        "decided": {
            "shape": {
                "leader": "compact-depth",
                "leader_vs_others": [pair("compact-depth", "vgg16-rgb", "compact-depth")]
                + [pair("compact-depth", "alexnet-depth", "tie")],
                "depth_vs_rgb": [],
            },
            "weight": {
                "leader": "alexnet-depth",
                "leader_vs_others": [pair("alexnet-depth", "compact-depth", "tie")]
                + [pair("alexnet-depth", "vgg16-rgb", "tie")],
                "depth_vs_rgb": [],
            },
        },
        "choice": {
            "grid": {"frame_stride": 8, "epochs": 8, "test_stride": 4, "lr": 0.003, "backbone_lr": "alexnet:0.0003"},
            "extractor": {"frame_stride": 8, "epochs": 8},
            "candidates": {"compact-depth": {"val_cross_entropy": 1.2}, "alexnet-depth": {"val_cross_entropy": 1.3}},
        },
        "extractor_seeds": {
            "shape": {"fold": 1, "seeds": [42, 43], "class_avg_acc": 0.4, "class_avg_acc_sd": 0.03}
            | {"class_avg_acc_by_seed": [0.38, 0.42]}
        },
    }
    text = grid_text(grid)
    assert "3 seeds (42, 43, 44" in text and "`alexnet:0.0003`" in text
    # vgg16-rgb's intervals are single values: said to show no spread on the garments, not a sure figure
    assert "An interval of one value ([20, 20], [33, 33]) belongs to a cell whose resamples all gave" in text
    assert "It does not mean the cell is surely there." in text
    # the intervals' own reach on so few garments, with the way to its measurement
    assert "these intervals are narrower than 95 %" in text and "(../docs/study.md#seeds-behind-every-table)" in text
    assert "## Seeds behind every table" in (REPO / "docs/study.md").read_text()
    shape, weight = (line for line in text.split("\n\n") if line.startswith(("**Shape", "**Weight")))
    # a ranking only where step 3 decided one; the rest cannot be told apart
    assert "it beats vgg16-rgb" in shape and "cannot tell it from alexnet-depth" in shape
    assert "it beats no other cell" in weight
    # intervals against chance: compact's clears 20 % for shape; for weight alexnet's 40 % clears 33 %
    assert "Interval above chance: compact-depth (1 of 3" in shape
    assert "Interval above chance: alexnet-depth (1 of 3" in weight
    assert "**compact-depth**" in text and "compact-depth 1.20, alexnet-depth 1.30" in text
    assert "shape 40.0 ± 3.0 (38.0, 42.0)" in text  # the extractor's seeds
    assert "Folds 1, 2, 3, 4" in text and "never tested" not in text and "The data has no" not in text
    # a data set without sweaters, one of whose shapes lacks a garment 4: chance over the 4 shapes present
    grid["folds"] = [1, 2, 3]
    grid["data"] = {
        "garments": {"pant": 4, "shirt": 3, "towel": 4, "tshirt": 4},
        "untested_garments": ["pant_4", "towel_4", "tshirt_4"],
        "classes_present": {"shape": ["pant", "shirt", "towel", "tshirt"], "weight": ["light", "medium", "heavy"]},
        "classes_absent": {"shape": ["sweater"], "weight": []},
    }
    text = grid_text(grid)
    shape = next(line for line in text.split("\n\n") if line.startswith("**Shape"))
    assert "(chance 25 %)" in shape and "Interval above chance: none (0 of 3" in shape  # 25 % is not above 25 %
    assert "pant_4, towel_4, tshirt_4 train in every fold and are never tested" in text
    assert "The data has no shape sweater: chance and every class average are over the classes present" in text


def test_the_seeds_sentence_names_step_4s_seeds_and_is_silent_for_one():
    three = {"shape": {"seeds": [42, 43, 44]}, "weight": {"seeds": [42, 43, 44]}}
    text = tables.seeds_sentence(three)
    assert "3 training seeds (42, 43, 44)" in text and "first seed's models (42)" in text  # the one wording test
    assert tables.seeds_sentence({"shape": {"seeds": [42]}}) == "" == tables.seeds_sentence({"shape": {}})
