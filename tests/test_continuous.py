import numpy as np
import pandas as pd
import pytest

from cpdyn.continuous import (
    accuracy_by_windows,
    baselines,
    decision_after,
    early_stop,
    moving_average,
    sequence_decision,
    sequence_scores,
    sequence_table,
    shape_prior_weights,
    summarise_task,
)
from cpdyn.metrics import ConfusionCounts, bootstrap_ci, ci, pct


def test_moving_average_against_a_hand_computed_example():
    p = np.array([[0.6, 0.4], [0.2, 0.8], [0.1, 0.9]])
    # MA_1 = (.6,.4); MA_2 = (.4,.6); MA_3 = (.3,.7)
    assert moving_average(p) == pytest.approx(np.array([[0.6, 0.4], [0.4, 0.6], [0.3, 0.7]]))
    # scores = mean of the MAs = (1.3/3, 1.7/3)
    assert sequence_scores(p) == pytest.approx([1.3 / 3, 1.7 / 3])
    assert sequence_decision(p) == 1


def test_the_decision_weighs_early_windows_more_than_a_plain_mean():
    # plain mean of windows favours class 1 (0.55), the mean of MAs favours class 0
    p = np.array([[1.0, 0.0], [0.3, 0.7], [0.3, 0.7], [0.2, 0.8]])
    assert p.mean(0)[1] > p.mean(0)[0]
    assert sequence_decision(p) == 0


def test_confusion_counts():
    cc = ConfusionCounts(("light", "medium", "heavy"))
    cc.add(["light", "light", "medium", "heavy", "heavy"], ["light", "heavy", "heavy", "heavy", "heavy"])
    cc.add(1, 1)
    assert cc.counts.tolist() == [[1, 0, 1], [0, 1, 1], [0, 0, 2]]
    assert cc.accuracy() == pytest.approx(4 / 6)
    assert cc.per_class_accuracy() == {"light": 0.5, "medium": 0.5, "heavy": 1.0}
    assert cc.row_normalised()[0].tolist() == [0.5, 0.0, 0.5]
    with pytest.raises(ValueError):
        cc.add([0, 1], [0])


def test_early_stop_waits_for_a_lead_held_for_patience_windows():
    p = np.array([[0.5, 0.5], [0.9, 0.1], [0.9, 0.1], [0.9, 0.1], [0.9, 0.1]])
    # MA gaps: 0, 0.4, 0.53, 0.6, 0.64 -> with margin 0.3 class 0 leads from window 2; 3 windows in a row at window 4
    assert early_stop(p, margin=0.3, patience=3) == 4
    assert early_stop(p, margin=0.3, patience=1) == 2
    assert early_stop(p, margin=0.99, patience=1) == len(p)  # never fires: all windows
    # the lead must be held by the same class
    flip = np.array([[1.0, 0.0], [0.0, 1.0], [0.0, 1.0], [0.0, 1.0], [0.0, 1.0], [0.0, 1.0]])
    # MA class 0: 1, .5, .33, .25, .2, .17 -> leader 0, tie, 1, 1, 1, 1
    assert early_stop(flip, margin=0.3, patience=2) == 4
    assert decision_after(flip, 1) == 0 and decision_after(flip, 6) == 1


def test_accuracy_by_windows_and_bootstrap():
    seqs = [(np.array([[0.9, 0.1], [0.1, 0.9], [0.1, 0.9]]), 1), (np.array([[0.2, 0.8], [0.2, 0.8]]), 1)]
    curve = accuracy_by_windows(seqs)
    # after 1 window: seq 1 says 0 (wrong), seq 2 says 1; after 3 windows seq 1's scores are (0.5, 0.5)+... -> still 0
    assert curve["windows"].tolist() == [1, 2, 3]
    assert curve["accuracy"].tolist()[0] == 0.5
    lo, hi = bootstrap_ci(np.array([1, 1, 0, 1, 0, 1, 1, 0, 1, 1]), n_boot=4000, seed=1)
    assert lo < 0.7 < hi and 0.3 < lo and hi <= 1.0
    assert bootstrap_ci(np.ones(5), n_boot=100, seed=0) == (1.0, 1.0)
    assert (lo, hi) == bootstrap_ci(np.array([1, 1, 0, 1, 0, 1, 1, 0, 1, 1]), n_boot=4000, seed=1)


def test_shape_prior_baseline_on_the_papers_class_mix():
    # the real catalogue: pant M H H H, shirt M M M M, sweater H H H H, towel L L L L, tshirt L L M L (garments 1-4)
    mix = {"pant": "MHHH", "shirt": "MMMM", "sweater": "HHHH", "towel": "LLLL", "tshirt": "LLML"}
    name = {"L": "light", "M": "medium", "H": "heavy"}
    videos = pd.DataFrame(
        [
            {"video_id": f"{s}_{g + 1}_move1", "garment": f"{s}_{g + 1}", "shape": s, "weight_class": name[w]}
            for s, ws in mix.items()
            for g, w in enumerate(ws)
        ]
    )
    train, test = videos[~videos.garment.str.endswith("_1")], videos[videos.garment.str.endswith("_1")]
    assert shape_prior_weights(train) == {
        "pant": "heavy",
        "shirt": "medium",
        "sweater": "heavy",
        "towel": "light",
        "tshirt": "light",
    }
    seq_w = test.assign(actual=test.weight_class, predicted="heavy")
    seq_s = test.assign(actual=test["shape"], predicted=test["shape"])
    base = baselines(train, {"shape": seq_s, "weight": seq_w}, n_boot=200, seed=0)
    assert base["weight"]["shape_prior_true_shape_acc"] == 0.8  # the 80% the issue quotes for the real split
    assert base["weight"]["shape_prior_predicted_shape_acc"] == 0.8  # a perfect shape decision
    assert base["shape"]["chance"] == 0.2 and base["weight"]["chance"] == pytest.approx(0.3333)


def test_sequence_table_and_summary():
    videos = pd.DataFrame(
        [
            {"video_id": "a", "garment": "pant_1", "shape": "pant"},
            {"video_id": "b", "garment": "towel_1", "shape": "towel"},
        ]
    )
    probs = {"a": np.array([[0.8, 0.2], [0.7, 0.3]]), "b": np.array([[0.6, 0.4], [0.1, 0.9], [0.1, 0.9]])}
    seq = sequence_table(probs, videos, "shape", ("pant", "towel"), margin=0.5, patience=1, window=3)
    assert seq["predicted"].tolist() == [
        "pant",
        "towel",
    ]  # b: MAs (.6,.4) (.35,.65) (.27,.73), their mean favours towel
    assert seq["window_acc"].tolist() == [1.0, pytest.approx(2 / 3)]
    assert seq["frames"].tolist() == [4, 5] and seq["early_frames"].tolist()[0] == 3
    s = summarise_task(seq, ("pant", "towel"), n_boot=100, seed=0)
    assert s["continuous_acc"] == 1.0 and s["sequences"] == 2 and s["continuous_class_avg_acc"] == 1.0


def test_pct_and_ci_print_shares_as_percentages():
    assert pct(0.4033) == "40.3" and pct(1) == "100.0"
    assert ci((0.284, 0.544)) == "[28, 54]" and ci([0.0, 0.126]) == "[0, 13]"


def test_the_motion_test_says_beats_averaging_and_reads_order_only_with_intervals_above_zero():
    from cpdyn.continuous import motion_test

    n = 60
    frame_ma = np.r_[np.ones(30), np.zeros(30)]  # the single frames' moving average: 50 %
    reads = {"recorded": np.ones(n), "shuffled": frame_ma, "reversed": np.zeros(n)}
    t = motion_test(reads, frame_ma, np.ones(n), n_boot=500, seed=0)
    assert t["continuous_acc"] == 1.0 and t["minus_frame_ma"] == 0.5 and t["minus_frame_ma_ci95"][0] > 0
    assert t["minus_shuffled"] == 0.5 and t["minus_reversed"] == 1.0 and t["shuffled_acc"] == 0.5
    assert t["beats_frame_ma"] and t["reads_order"]
    outlines = {order: frame_ma for order in ("recorded", "shuffled", "reversed")}  # order changes nothing
    t = motion_test(outlines, frame_ma, frame_ma, n_boot=500, seed=0)
    assert t["minus_frame_ma"] == 0 and t["minus_shuffled_ci95"] == [0, 0]
    assert not t["beats_frame_ma"] and not t["reads_order"] and "beats_readout" not in t
    t = motion_test(reads, frame_ma, np.ones(n), n_boot=500, seed=0, readout_ok=np.ones(n))  # readout as good
    assert t["beats_frame_ma"] and t["minus_readout"] == 0 and not t["beats_readout"]
    t = motion_test(reads, frame_ma, np.ones(n), n_boot=500, seed=0, readout_ok=frame_ma)
    assert t["minus_readout"] == 0.5 and t["minus_readout_ci95"][0] > 0 and t["beats_readout"]


def test_the_cluster_bootstrap_resamples_garments_not_sequences():
    # 4 garments of 10 drops each, every drop of a garment decided alike (as drops of one garment tend to be)
    correct = np.repeat([1, 1, 0, 1], 10).astype(float)
    garments = np.repeat(["a_1", "b_1", "c_1", "d_1"], 10)
    naive = bootstrap_ci(correct, n_boot=4000, seed=0)
    cluster = bootstrap_ci(correct, n_boot=4000, seed=0, clusters=garments)
    assert cluster[1] - cluster[0] > 2 * (naive[1] - naive[0])  # 4 independent garments, not 40 drops
    assert cluster == bootstrap_ci(correct, n_boot=4000, seed=0, clusters=garments)  # seeded
    assert cluster[0] >= 0.0 and cluster[1] <= 1.0
    # one sequence per cluster: the same kind of interval as over sequences
    one_each = bootstrap_ci(correct, n_boot=4000, seed=0, clusters=np.arange(40))
    assert abs((one_each[1] - one_each[0]) - (naive[1] - naive[0])) < 0.06
    # unequal clusters: the mean over the drawn clusters' sequences (a ratio), never outside the values
    lo, hi = bootstrap_ci(np.array([1.0, 1, 1, 0]), n_boot=500, seed=1, clusters=["x", "x", "x", "y"])
    assert 0.0 <= lo <= 0.75 <= hi <= 1.0


def test_pooled_baselines_judge_each_sequence_against_its_own_folds_training_garments():
    train = {
        1: pd.DataFrame(
            {"shape": ["pant", "pant"], "weight_class": ["heavy", "heavy"], "garment": ["pant_2", "pant_3"]}
        ),
        2: pd.DataFrame(
            {"shape": ["pant", "pant"], "weight_class": ["light", "light"], "garment": ["pant_1", "pant_3"]}
        ),
    }
    seq = pd.DataFrame(
        {
            "video_id": ["pant_1_move1", "pant_1_move2", "pant_2_move1", "pant_2_move2"],
            "garment": ["pant_1", "pant_1", "pant_2", "pant_2"],
            "shape": ["pant"] * 4,
            "fold": [1, 1, 2, 2],
            "actual": ["heavy", "heavy", "light", "light"],
            "predicted": ["heavy"] * 4,
        }
    )
    base = baselines(train, {"weight": seq}, n_boot=200, seed=0)["weight"]
    assert base["majority_acc"] == 1.0  # fold 1's majority is heavy, fold 2's light: each right on its own fold
    assert base["majority_class"] == {"1": "heavy", "2": "light"}
    assert base["shape_prior_true_shape_acc"] == 1.0
    assert base["shape_prior"] == {"1": {"pant": "heavy"}, "2": {"pant": "light"}}


def _seed_outcome(fold, garments, motion_ok, frame_ok, readout_ok):
    import pandas as pd

    from cpdyn.evaluation.predict import FoldOutcome

    n = len(garments)
    seq = pd.DataFrame({"video_id": [f"{g}_move{i}" for i, g in enumerate(garments)], "garment": garments})
    ones = np.ones(n)
    out = FoldOutcome(fold, sequences={"shape": seq}, frame_ma_ok={"shape": np.asarray(frame_ok, float)})
    orders = lambda ok, shuffled: {"recorded": np.asarray(ok, float), "shuffled": shuffled, "reversed": shuffled}  # noqa: E731
    out.motion = {
        "shape": {
            "motion": {**orders(motion_ok, np.zeros(n)), "early": ones},
            "frame": {**orders(readout_ok, np.asarray(readout_ok, float)), "early": ones},
        }
    }
    return out


def test_the_motion_tests_pool_the_training_seeds_and_report_each_seeds_own():
    from cpdyn.config import ContinuousConfig
    from cpdyn.evaluation.pooling import pool_seeds

    cfg = ContinuousConfig(window=3, margin=0.2, patience=3, n_boot=200, precision="fp32", seed=0)
    garments = [f"pant_{g}" for g in range(1, 9) for _ in range(2)]  # 8 garments, 2 sequences each
    frame_ok = [0, 1] * 8  # the single frames' moving average: half right
    strong = [1] * 16  # a seed whose motion model is right everywhere ...
    weak = [0, 1] * 8  # ... and one no better than averaging
    by_seed = {
        42: [_seed_outcome(1, garments, strong, frame_ok, frame_ok)],
        43: [_seed_outcome(1, garments, weak, frame_ok, frame_ok)],
    }
    motion = pool_seeds(by_seed, cfg)["shape"]["motion"]
    seeds = motion["seeds"]
    assert seeds["seeds"] == [42, 43] and motion["sequences"] == 32  # every seed's sequences pooled
    assert motion["continuous_acc"] == pytest.approx(0.75) == seeds["continuous_acc_mean"]  # the seed mean
    assert seeds["per_seed"]["42"]["continuous_acc"] == 1.0 and seeds["per_seed"]["43"]["continuous_acc"] == 0.5
    assert seeds["per_seed"]["42"]["beats_frame_ma"] and not seeds["per_seed"]["43"]["beats_frame_ma"]
    assert seeds["beats_frame_ma_every_seed"] is False  # the weak seed's own interval includes zero
    assert seeds["continuous_acc_std"] == pytest.approx(np.std([1.0, 0.5], ddof=1), abs=1e-4)
    assert motion["minus_frame_ma"] == pytest.approx(0.25)  # the seed-pooled paired gain, seeds together


def _summary_outcome(fold, garments, shape_predicted, weight_predicted):
    """One fold's sequences of both tasks (pants, heavy) with the given decisions, each video's single frames
    (two frames: one right, one wrong, for either task) and its training videos (two heavy pants)."""
    import pandas as pd

    from cpdyn.evaluation.predict import FoldOutcome

    videos = [f"{g}_move1" for g in garments]
    common = {"video_id": videos, "garment": garments, "shape": ["pant"] * len(videos), "fold": fold}
    common |= {"windows": 3, "window_acc": 0.5, "early_windows": 3, "early_frames": 5, "frames": 5}
    out = FoldOutcome(fold)
    for task, actual, predicted, other in (
        ("shape", "pant", shape_predicted, "towel"),
        ("weight", "heavy", weight_predicted, "light"),
    ):
        out.sequences[task] = pd.DataFrame(
            {**common, "actual": actual, "predicted": predicted, "early_predicted": predicted}
        )
        classes = ("pant", "shirt", "sweater", "towel", "tshirt") if task == "shape" else ("light", "medium", "heavy")
        rows = []
        for v in videos:
            for k, said in enumerate((actual, other)):
                rows.append({"video_id": v, "frame_index": k, "task": task, "actual": actual, "predicted": said})
                rows[-1] |= {f"p_{c}": 0.1 + 0.8 * (c == said) for c in classes}
        out.single[task] = pd.DataFrame(rows)
        out.probs[task] = {v: np.tile([0.1 + 0.8 * (c == predicted) for c in classes], (3, 1)) for v in videos}
    out.train_videos = pd.DataFrame(
        {"video_id": ["a", "b"], "garment": ["pant_9", "pant_9"], "shape": "pant", "weight_class": "heavy"}
    )
    return out


def test_step_5s_summary_is_the_seed_mean_and_the_shape_prior_reads_each_seeds_own_shape():
    from cpdyn.config import ContinuousConfig
    from cpdyn.evaluation.pooling import pool_folds

    cfg = ContinuousConfig(window=3, margin=0.2, patience=3, n_boot=200, precision="fp32", seed=0)
    garments = {1: ["pant_1", "pant_2"], 2: ["pant_3", "pant_4"]}
    # seed 42 right on every sequence of both tasks; seed 43 wrong on both tasks of fold 1's garments
    by_seed = {
        42: [_summary_outcome(f, g, "pant", "heavy") for f, g in garments.items()],
        43: [
            _summary_outcome(1, garments[1], "towel", "light"),
            _summary_outcome(2, garments[2], "pant", "heavy"),
        ],
    }
    ev = pool_folds(by_seed, cfg)
    shape, weight = ev.summary["shape"], ev.summary["weight"]
    assert shape["seeds"] == [42, 43] and shape["sequences"] == 4  # four test sequences, each decided per seed
    assert shape["continuous_acc"] == pytest.approx(0.75) == weight["continuous_acc"]  # mean of 1.0 and 0.5
    assert shape["single_frame_acc"] == pytest.approx(0.5)  # the single frames once, not once per seed
    assert shape["continuous_minus_single"] == pytest.approx(0.25)  # the seeds' decisions paired with them
    assert ev.fold_summaries["shape"]["1"]["continuous_acc"] == pytest.approx(0.5)  # fold 1: 1.0 and 0.0
    assert (
        ev.fold_summaries["shape"]["2"]["continuous_acc"] == 1.0 and ev.fold_summaries["shape"]["2"]["sequences"] == 2
    )
    # the weight read off the predicted shape: pant -> heavy where a seed said pant; seed 43 said towel on fold 1
    assert ev.baselines["weight"]["shape_prior_predicted_shape_acc"] == pytest.approx(0.75)
    assert len(ev.sequences["shape"]) == 4 and set(ev.sequences["shape"]["predicted"]) == {"pant"}  # seed 42's
    assert ev.curves["shape"]["accuracy"].tolist() == pytest.approx([0.75] * 3)  # after 1, 2, 3 windows: both seeds
