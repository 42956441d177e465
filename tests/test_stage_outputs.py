"""The functions the stage notebooks call to tabulate, draw and write their results (moved out of the
notebooks so that the notebooks only lay results out)."""

import json

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import pytest  # noqa: E402

from cpdyn.evaluation import tables  # noqa: E402
from cpdyn.metrics import ConfusionCounts  # noqa: E402
from cpdyn.report import pages as report  # noqa: E402
from tests.conftest import REPO
from tests.recipes import run_spec  # noqa: E402

CONTINUOUS = json.loads((REPO / "reports/continuous_summary.json").read_text())


def _sequences():
    rows = [("pant_1_move1", "shape", "pant", "pant"), ("towel_1_move1", "shape", "towel", "pant")]
    rows += [("pant_1_move1", "weight", "heavy", "heavy"), ("towel_1_move1", "weight", "light", "heavy")]
    return pd.DataFrame(rows, columns=["video_id", "task", "actual", "predicted"])


def _windows(n=4):
    rows = []
    for v in ("pant_1_move1", "towel_1_move1"):
        for task, k in (("shape", 5), ("weight", 3)):
            for i in range(n):
                p = np.full(k, 1 / k)
                rows.append({"task": task, "video_id": v, "window": i + 1, "last_frame": i + 3})
                rows[-1].update({f"p_{c}": x for c, x in zip(report_classes(task), p)})
    return pd.DataFrame(rows)


def report_classes(task):
    from cpdyn.labels import TASK_CLASSES

    return TASK_CLASSES[task]


def test_continuous_tables_print_the_metrics_as_percentages():
    table = tables.continuous_table(CONTINUOUS)
    s = CONTINUOUS["shape"]
    assert table.loc["shape", "continuous (MA)"] == f"{100 * s['continuous_acc']:.1f}"
    lo, hi = s["continuous_ci95"]
    assert table.loc["shape", "continuous 95% CI"] == f"[{100 * lo:.0f}, {100 * hi:.0f}]"
    assert table.loc["weight", "paper single → continuous"] == "48.3 → 60"
    base = tables.baselines_table(CONTINUOUS)
    majority = CONTINUOUS["weight"]["baselines"]["majority_class"]  # a class, or one per fold when folds differ
    if isinstance(majority, dict):
        majority = "; ".join(f"fold {k}: {v}" for k, v in majority.items())
    assert list(base.loc["weight"].index) == [
        "chance",
        f"majority class ({majority})",
        "shape prior, true shape",
        "shape prior, predicted shape",
        "single frames, moving average (no LSTM)",
        "this run: continuous (MA)",
    ]
    fm = CONTINUOUS["weight"]["frame_ma_ci95"]
    assert base.loc[("weight", "single frames, moving average (no LSTM)"), "95% CI"] == (
        f"[{100 * fm[0]:.0f}, {100 * fm[1]:.0f}]"
    )
    assert base.loc[("shape", "chance"), "accuracy"] == "20.0" and base.loc[("shape", "chance"), "95% CI"] == ""
    early = tables.early_stop_table(CONTINUOUS)
    assert early.loc["frames used (mean)", "shape"] == s["early_frames_mean"]
    study = tables.study_table(CONTINUOUS)
    assert study.loc["weight", "continuous − single [95% CI]"].startswith(
        f"{100 * CONTINUOUS['weight']['continuous_minus_single']:+.1f} ["
    )
    assert study.loc["shape", "shape prior (true shape)"] == ""  # weight only
    assert study.loc["shape", "continuous − single-frame MA [95% CI]"].startswith(
        f"{100 * CONTINUOUS['shape']['continuous_minus_frame_ma']:+.1f} ["
    )


def test_continuous_confusions_count_one_decision_per_sequence():
    from cpdyn.evaluation.pooling import Evaluation

    by_task = {t: g for t, g in _sequences().groupby("task", sort=False)}
    counted = Evaluation({}, by_task, {}, {}, {}, pd.DataFrame()).confusions()  # what step 5 writes
    cms = tables.continuous_confusions(json.loads(json.dumps(counted)))  # what the notebooks and the report draw
    assert list(cms) == [
        "continuous shape (moving average), 2 sequences",
        "continuous weight (moving average), 2 sequences",
    ]
    shape = cms["continuous shape (moving average), 2 sequences"]
    assert shape.counts.sum() == 2 and shape.counts[0, 0] == 1 and shape.counts[3, 0] == 1


def test_window_probabilities_come_back_in_window_order():
    windows = _windows().sample(frac=1, random_state=0)  # shuffled rows
    probs = tables.window_probabilities(windows, "weight")
    assert sorted(probs) == ["pant_1_move1", "towel_1_move1"] and probs["pant_1_move1"].shape == (4, 3)
    seqs, all_probs, first = tables.traces_by_task(_sequences(), windows)
    assert list(seqs) == ["shape", "weight"] and first == 3 and all_probs["shape"]["towel_1_move1"].shape == (4, 5)
    from cpdyn.evaluation.figures import ma_traces_by_task

    figs = ma_traces_by_task(seqs, all_probs, first)
    assert [len(f.axes) for f in figs] == [2, 2]  # one panel per actual class shown
    plt.close("all")


def test_paper_tables_have_their_titles(tmp_path):
    assert report.paper_tables(tmp_path) == []
    pd.DataFrame(
        {"Feature extractor": ["AlexNet"], "Source": ["Depth (cpdyn)"], "P": [40.0], "Average": [40.0]}
    ).to_csv(tmp_path / "table_shape.csv", index=False)
    (styled,) = report.paper_tables(tmp_path)
    assert styled.caption == "Table 1 · shape" and "40.0" in styled.to_html()
    pd.DataFrame(
        {"Feature extractor": ["AlexNet"], "Source": ["cpdyn"], "Average": [40.0], "val CE": [1.503], "s": [36.4]}
    ).to_csv(tmp_path / "table_shape.csv", index=False)
    html = report.paper_tables(tmp_path)[0].to_html()
    assert ">1.50<" in html and ">36<" in html and ">40.0<" in html  # the score to a hundredth, whole seconds


def test_the_evaluation_tables_hold_every_window_and_sequence():
    pytest.importorskip("torch")
    from cpdyn.evaluation.outputs import window_table
    from cpdyn.evaluation.pooling import sequences_table

    probs = {"weight": {"a": np.array([[0.2, 0.3, 0.5], [0.1, 0.8, 0.1]]), "b": np.array([[1.0, 0.0, 0.0]])}}
    table = window_table(probs, window=3)
    assert table[["video_id", "window", "last_frame"]].values.tolist() == [["a", 1, 3], ["a", 2, 4], ["b", 1, 3]]
    assert table.loc[1, "p_medium"] == 0.8 and set(table.task) == {"weight"}
    seq = sequences_table({"shape": pd.DataFrame({"video_id": ["a"]}), "weight": pd.DataFrame({"video_id": ["b"]})})
    assert seq.values.tolist() == [["a", "shape"], ["b", "weight"]]


def test_mean_window_accuracy_averages_over_videos_not_windows():
    from cpdyn.dynamics.train import mean_window_accuracy

    probs = {"a": np.array([[0.9, 0.1], [0.8, 0.2], [0.1, 0.9], [0.7, 0.3]]), "b": np.array([[0.2, 0.8]])}
    assert mean_window_accuracy(probs, {"a": 0, "b": 0}) == pytest.approx((3 / 4 + 0) / 2)


def test_ablation_headline_and_figure_inputs():
    from cpdyn.ablation.outputs import headline_metrics, selected_confusions, task_histories
    from cpdyn.ablation.train import RunResult

    grid = {"alexnet-depth": {"shape": {"frame_acc": 0.4, "class_avg_acc": 0.41, "val_acc": 0.5, "epoch": 3}}}
    head = headline_metrics(grid, "alexnet-depth", [1])
    assert head == {
        "selected": "alexnet-depth",
        "folds": [1],
        "shape_test_acc": 0.4,
        "shape_test_class_avg_acc": 0.41,
        "shape_val_acc": 0.5,
    }
    cm = ConfusionCounts(("light", "medium", "heavy")).add([0, 1], [0, 2])
    history = pd.DataFrame({"epoch": [1], "train_loss": [1.0], "train_weight_acc": [0.5], "val_weight_acc": [0.4]})
    spec = lambda b, fold: run_spec(b, "depth", ("weight",), fold=fold)  # noqa: E731
    results = [
        RunResult(spec("alexnet", 1), history, pd.DataFrame(), {"weight": cm}, None),
        RunResult(spec("vgg16", 1), history, pd.DataFrame(), {"weight": cm}, None),
        RunResult(spec("alexnet", 2), history, pd.DataFrame(), {"weight": cm}, None),
    ]
    assert list(selected_confusions(results, ("alexnet", "depth"), 1)) == ["AlexNet (depth) · weight · fold 1"]
    curves = task_histories(results, 1)
    assert list(curves) == ["AlexNet (depth) · weight", "VGG16 (depth) · weight"]
    assert list(curves["AlexNet (depth) · weight"].columns) == ["epoch", "train_loss", "train_acc", "val_acc"]


def test_segmentation_metrics_report_iou_only_with_ground_truth(tmp_path):
    from cpdyn.segmentation.run import write_metrics

    frames = pd.DataFrame({"video_id": ["p_1_m1", "p_1_m1", "t_1_m1"], "iou": [0.9, 1.0, 0.8]})
    m = write_metrics(frames, 64, tmp_path / "m.json")
    assert m == json.loads((tmp_path / "m.json").read_text())
    assert (m["frames"], m["videos"], m["iou_min"], m["iou_median"]) == (
        3,
        2,
        0.8,
        0.9,
    )
    m = write_metrics(frames.assign(iou=np.nan), 64, tmp_path / "m.json")
    assert m == {"frames": 3, "videos": 2, "input_px": 64}


def test_video_split_matches_the_split_load_videos_uses(tmp_path):
    from cpdyn.frames import video_split

    videos = pd.DataFrame(
        {
            "video_id": [f"pant_{g}_move{d}" for g in (1, 2, 3) for d in (1, 2, 3)],
            "garment": [f"pant_{g}" for g in (1, 2, 3) for _ in range(3)],
        }
    ).sample(frac=1, random_state=1)
    videos.to_csv(tmp_path / "videos.csv", index=False)
    split = video_split(tmp_path / "videos.csv", fold=1, val_garments=1)
    assert split.video_id.tolist() == sorted(videos.video_id)
    assert (split.split == "test").sum() == 3 and set(split[split.split == "val"].garment) == {"pant_2"}
    split[["video_id", "split"]].assign(split="train").to_csv(tmp_path / "saved.csv", index=False)
    assert set(video_split(tmp_path / "videos.csv", split_csv=tmp_path / "saved.csv").split) == {"train"}


def test_continuous_headline_holds_a_few_numbers_per_task():
    from cpdyn.evaluation.pooling import headline

    shape, weight = headline(CONTINUOUS["shape"]), headline(CONTINUOUS["weight"])
    figures = ["single_frame_acc", "frame_ma_acc", "continuous_acc", "continuous_minus_single", "early_acc"]
    assert list(shape) == ["test_garments", "test_sequences", *figures]
    assert shape["test_sequences"] == CONTINUOUS["shape"]["sequences"] and isinstance(shape["test_garments"], int)
    assert weight["shape_prior_acc"] == CONTINUOUS["weight"]["baselines"]["shape_prior_predicted_shape_acc"]
    assert all(isinstance(weight[k], float) for k in weight if not k.startswith("test_"))


def test_a_cut_or_missing_stage_json_is_a_named_error_with_the_stage_to_rerun(tmp_path):
    from cpdyn.errors import CpdynError

    path = tmp_path / "continuous.json"
    with pytest.raises(CpdynError, match=r"continuous.json is missing: run the continuous stage again \(dvc repro"):
        report.read_stage_json(path, "continuous")
    path.write_text('{"shape": {"continuous_acc": 0.5')  # cut mid-write
    with pytest.raises(CpdynError, match="is not the JSON the continuous stage writes .*dvc repro continuous"):
        report.read_stage_json(path, "continuous")
    path.write_text("[1, 2]")
    with pytest.raises(CpdynError, match="holds a list, not the object"):
        report.read_stage_json(path, "continuous")
    path.write_text('{"shape": {"continuous_acc": 0.5}}')
    assert report.read_stage_json(path, "continuous") == {"shape": {"continuous_acc": 0.5}}
    # the report names the stage that writes each metrics file: dynamics.json is step 5's
    assert report.METRICS_STAGE["dynamics"] == "continuous" and report.METRICS_STAGE["ablation"] == "ablation"
