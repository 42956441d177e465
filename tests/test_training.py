"""Steps 3-4 training: resume after interruption, determinism, the two LSTM schemes, tables."""

import numpy as np
import pandas as pd
import pytest
import torch

from cpdyn.ablation.grid import (
    ablation_grid,
    candidate_cells,
    choose_extractor,
    fold_runs,
    untested_garments,
)
from cpdyn.ablation.outputs import paper_table
from cpdyn.ablation.train import RunResult, train_classifier
from cpdyn.config import LstmConfig, TrainConfig
from cpdyn.dynamics import feature_cache as fc
from cpdyn.dynamics import train as dy
from cpdyn.dynamics.paper_lstm import FeatureLSTM, window_index
from cpdyn.errors import ParamError
from cpdyn.frames import DEPTH_FULL_SCALE_MM, VideoSet, video_frames
from cpdyn.labels import SHAPES, TASK_CLASSES, WEIGHT_CLASSES
from cpdyn.metrics import ConfusionCounts
from cpdyn.params_schema import parse_folds
from tests.recipes import lstm_config, paper_net, run_spec, train_config

WEIGHT_OF = {"pant": "heavy", "shirt": "medium", "sweater": "heavy", "towel": "light", "tshirt": "light"}


def toy_videos(frames=6, side=32, drops=2, seed=0) -> VideoSet:
    """Two garments per shape, each shape a bright square at its own place: learnable in a few epochs."""
    rng = np.random.default_rng(seed)
    rows, inputs = [], {}
    for si, shape in enumerate(SHAPES):
        for g in (1, 2):
            for d in range(1, drops + 1):
                vid = f"{shape}_{g}_move{d}"
                x = rng.random((frames, side, side), dtype=np.float32) * 0.1
                x[:, 4 * si : 4 * si + 10, 4:14] += 0.8
                depth_mm = np.round(x * DEPTH_FULL_SCALE_MM).astype(np.uint16)  # as step 2 stores depth
                inputs[vid] = video_frames({"depth": depth_mm}, "depth", 16, "paper")
                rows.append(
                    {
                        "video_id": vid,
                        "garment": f"{shape}_{g}",
                        "shape": shape,
                        "weight_class": WEIGHT_OF[shape],
                        "split": "test" if g == 1 else ("val" if d == drops else "train"),
                    }
                )
    return VideoSet(pd.DataFrame(rows), inputs)


CFG = train_config(epochs=3, batch_size=8, lr=1e-3, optimiser="adam", precision="fp32", seed=7)


def _net(seed=7, backbone="alexnet"):
    return paper_net(backbone, "depth", {"shape": 5, "weight": 3}, head="16", seed=seed)


def test_classifier_training_is_deterministic_and_learns():
    data = toy_videos()
    h1 = train_classifier(_net(), data.subset("train"), data.subset("val"), CFG, progress=False)
    h2 = train_classifier(_net(), data.subset("train"), data.subset("val"), CFG, progress=False)
    pd.testing.assert_frame_equal(h1, h2)
    assert list(h1.epoch) == [1, 2, 3]
    assert h1.train_loss.iloc[-1] < h1.train_loss.iloc[0]


@pytest.mark.slow  # make test runs it; make test-fast keeps under a minute
def test_bf16_training_is_deterministic_too():
    """On the compact CNN: bf16 is emulated on an AVX2 CPU, and AlexNet takes three times as long."""
    data = toy_videos()
    cfg = TrainConfig(**{**CFG.__dict__, "precision": "bf16", "epochs": 2})
    h1 = train_classifier(_net(backbone="compact"), data.subset("train"), data.subset("val"), cfg, progress=False)
    h2 = train_classifier(_net(backbone="compact"), data.subset("train"), data.subset("val"), cfg, progress=False)
    pd.testing.assert_frame_equal(h1, h2)


def test_an_interrupted_classifier_training_resumes_from_its_last_epoch(tmp_path):
    data = toy_videos()
    ckpt = tmp_path / "run.pt"

    def train(net, name="x", **kwargs):
        return train_classifier(
            net, data.subset("train"), data.subset("val"), CFG, run_params={"name": name}, progress=False, **kwargs
        )

    full_net = _net()
    full = train_classifier(full_net, data.subset("train"), data.subset("val"), CFG, progress=False)
    part = train(_net(), checkpoint=ckpt, stop_after_epoch=1)
    assert list(part.epoch) == [1] and ckpt.exists()
    resumed_net = _net(seed=99)  # a fresh process: the weights come from the checkpoint
    resumed = train(resumed_net, checkpoint=ckpt)
    pd.testing.assert_frame_equal(resumed, full)
    assert all(
        torch.equal(a, b)
        for a, b in zip(full_net.state_dict().values(), resumed_net.state_dict().values(), strict=True)
    )
    # other params never continue a stale checkpoint
    other = train(_net(), "y", checkpoint=ckpt, stop_after_epoch=1)
    assert list(other.epoch) == [1]


LCFG = lstm_config(epochs=3, batch_size=4, lr=1e-3, precision="fp32", seed=3)


def _frozen(backbone="alexnet"):
    """The toy videos and a frozen extractor trained one epoch on them. ``compact``'s feature maps are 48 x 2 x 2 and
    the LSTM on them learns; AlexNet's are 256 x 1 x 1, on which the LSTM of seed 3 outputs nothing above zero
    (ReLU), so its gradients are zero and its weights stay at their start."""
    data = toy_videos()
    net = _net(backbone=backbone)
    train_classifier(
        net, data.subset("train"), data.subset("val"), TrainConfig(**{**CFG.__dict__, "epochs": 1}), progress=False
    )
    return data, fc.freeze(net)


def _moved(lstm, seed: int) -> float:
    """How far an LSTM's weights moved from the ones ``seed`` starts it with."""
    torch.manual_seed(seed)
    start = FeatureLSTM(lstm.map_hw).state_dict()
    return max((v - start[k]).abs().max().item() for k, v in lstm.state_dict().items())


def test_an_interrupted_lstm_training_resumes_and_is_deterministic(tmp_path):
    data, net = _frozen("compact")
    lstm_a, full = dy.train_lstm(net, "shape", data.subset("train"), data.subset("val"), LCFG, progress=False)
    assert _moved(lstm_a, LCFG.seed) > 1e-3  # it learns: what is resumed is a moving run
    _, again = dy.train_lstm(net, "shape", data.subset("train"), data.subset("val"), LCFG, progress=False)
    pd.testing.assert_frame_equal(full, again)
    ckpt = tmp_path / "lstm.pt"
    dy.train_lstm(
        net, "shape", data.subset("train"), data.subset("val"), LCFG, ckpt, progress=False, stop_after_epoch=2
    )
    lstm_b, resumed = dy.train_lstm(net, "shape", data.subset("train"), data.subset("val"), LCFG, ckpt, progress=False)
    pd.testing.assert_frame_equal(resumed, full)
    assert all(
        torch.equal(a, b) for a, b in zip(lstm_a.state_dict().values(), lstm_b.state_dict().values(), strict=True)
    )
    assert set(full.columns) >= {"train_mse_per_element", "val_mse_per_element", "train_acc", "val_acc", "lr"}


@pytest.mark.slow  # make test runs it; make test-fast keeps under a minute
def test_cached_features_train_exactly_like_the_original_per_window_scheme():
    data, net = _frozen("compact")
    cfg = LstmConfig(**{**LCFG.__dict__, "batch_size": 1, "epochs": 2})
    lstm, cached = dy.train_lstm(net, "weight", data.subset("train"), data.subset("val"), cfg, progress=False)
    assert _moved(lstm, cfg.seed) > 1e-3
    _, original = dy.train_lstm(
        net,
        "weight",
        data.subset("train"),
        data.subset("val"),
        LstmConfig(**{**cfg.__dict__, "scheme": "per_window"}),
        progress=False,
    )
    pd.testing.assert_frame_equal(cached, original, rtol=1e-4)


def test_windows_and_window_probabilities():
    assert window_index({"a": 6, "b": 4}, 3) == [("a", 0), ("a", 1), ("a", 2), ("b", 0)]
    data, net = _frozen()
    lstm, _ = dy.train_lstm(
        net,
        "shape",
        data.subset("train"),
        data.subset("val"),
        LstmConfig(**{**LCFG.__dict__, "epochs": 1}),
        progress=False,
    )
    maps = fc.feature_maps(net, data.inputs["pant_1_move1"], "fp32")
    p = dy.window_probabilities(lstm, net, "shape", maps, 3, "fp32")
    assert p.shape == (6 - 3 + 1, 5) and np.allclose(p.sum(1), 1, atol=1e-5)
    first = torch.softmax(net.classify(lstm(maps[None, 0:3]), "shape"), 1)[0].detach().numpy()
    assert np.allclose(p[0], first, atol=1e-5)


def test_paper_tables_put_ours_next_to_the_papers():
    cm = ConfusionCounts(SHAPES).add(["pant", "pant", "shirt", "towel"], ["pant", "shirt", "shirt", "pant"])
    wm = ConfusionCounts(WEIGHT_CLASSES).add(["light", "heavy"], ["light", "light"])
    history = pd.DataFrame({"epoch": [1, 2], "val_shape_loss": [2.0, 1.25], "val_weight_loss": [1.0, 0.9]})
    history["selected"] = [False, True]
    r = RunResult(
        run_spec("alexnet", "depth", ("shape", "weight")),
        history,
        pd.DataFrame(),
        {"shape": cm, "weight": wm},
        train_flops=2.5e12,
        seconds=31.4,
    )
    entry = {"class_avg_ci95": [0.2, 0.805], "ensemble_class_avg_acc": 0.4, "val_cross_entropy": 1.25}
    grid = {"alexnet-depth": {"shape": entry, "weight": entry}, "compact-depth": {"shape": entry}}
    t1 = paper_table([r], "shape", grid, list(TASK_CLASSES["shape"]))
    assert list(t1.columns) == [
        *["P", "SH", "SW", "TW", "TS", "Average"],
        *["95 % CI", "ensemble", "seeds", "val CE", "TFLOP", "s"],
    ]
    ours = t1.loc[("AlexNet (depth)", "cpdyn")]
    # the interval in whole percent, the ensemble, the seeds, the kept epochs' validation cross-entropy, the cost
    assert (ours["95 % CI"], ours["ensemble"], ours["seeds"], ours["val CE"]) == ("[20, 80]", "40.0", "1", "1.250")
    assert (ours["TFLOP"], ours["s"]) == ("2.50", "31")
    assert t1.loc[("AlexNet (depth)", "paper")][["95 % CI", "val CE", "TFLOP", "s"]].tolist() == [""] * 4
    assert (
        ours["P"] == "50.0" and ours["SH"] == "100.0" and ours["TW"] == "0.0" and ours["SW"] == ""
    )  # no sweater unseen
    assert ours["Average"] == "50.0"  # mean over the classes present: (50 + 100 + 0) / 3
    assert t1.loc[("AlexNet (depth)", "paper")]["Average"] == "47.6"
    t2 = paper_table([r], "weight", grid, list(TASK_CLASSES["weight"]))
    assert list(t2.columns)[:4] == ["Light", "Medium", "Heavy", "Average"]
    assert t2.loc[("AlexNet (depth)", "paper")].tolist()[:4] == ["72.0", "18.0", "55.0", "48.3"]
    compact = RunResult(run_spec("compact", "depth", ("shape",)), history, pd.DataFrame(), {"shape": cm})
    t3 = paper_table(
        [r, compact], "shape", grid, list(TASK_CLASSES["shape"])
    )  # cpdyn's own backbone after the paper's, with no paper row
    assert list(t3.index)[-1] == ("compact CNN (depth)", "cpdyn") and ("compact CNN (depth)", "paper") not in t3.index


def test_the_grid_from_params_trains_every_cell_on_the_same_frames():
    common = {"weights": "none", "head": "paper", "depth_input": "paper", "pool": "backbone"}
    grid = ablation_grid(
        backbones=["alexnet", "vgg16"],
        modalities=["depth", "rgb"],
        tasks=["shape", "weight"],
        networks="separate",
        fold=1,
        frame_stride=16,
        test_stride=4,
        seeds=(42,),
        **common,
    )
    assert len(grid) == 8 and {g.tasks for g in grid} == {("shape",), ("weight",)} and {g.fold for g in grid} == {1}
    assert {(g.frame_stride, g.test_stride) for g in grid} == {(16, 4)}  # the same frames for all
    joint = ablation_grid(
        backbones=["alexnet"],
        modalities=["depth"],
        tasks=["shape", "weight"],
        networks="joint",
        fold=1,
        frame_stride=16,
        test_stride=4,
        seeds=(42,),
        **common,
    )
    extractor = fold_runs(joint, [("alexnet", "depth")], parse_folds("all", {"pant": {1, 2, 3, 4}}), 2)
    assert [g.fold for g in extractor] == [1, 2, 3, 4] and extractor[0].tasks == ("shape", "weight")
    assert {(g.frame_stride, g.test_stride) for g in extractor} == {(2, 1)} and extractor[0].name != joint[0].name
    with pytest.raises(ValueError, match="ablation.folds"):
        parse_folds("5", {"pant": {1, 2, 3, 4}})


def test_the_folds_are_the_garment_numbers_every_shape_has():
    five = {"pant": {1, 2, 3, 4, 5}, "towel": {1, 2, 3, 4, 5}}
    assert parse_folds("all", five) == [1, 2, 3, 4, 5]  # garment 5 is tested too
    assert parse_folds("all", {"pant": {1, 2, 3}, "towel": {1, 2, 3}}) == [1, 2, 3]  # no fold 4 to fail on
    uneven = {"pant": {1, 2, 3, 4}, "shirt": {1, 2, 3}, "towel": {1, 2, 3, 4}}
    assert parse_folds("all", uneven) == [1, 2, 3]
    assert untested_garments(uneven, [1, 2, 3]) == ["pant_4", "towel_4"]  # named, not silently untested
    assert parse_folds("3,1", uneven) == [3, 1]
    with pytest.raises(
        ParamError,
        match=r"fold 4 holds out garment 4 of every shape, but shirt has no garment 4 "
        r"\(pant 1, 2, 3, 4; shirt 1, 2, 3; towel 1, 2, 3, 4\).*every shape has \(1, 2, 3\)",
    ):
        parse_folds("1,4", uneven)
    with pytest.raises(ParamError, match="no garment number is shared by every shape"):
        parse_folds("all", {"pant": {1}, "towel": {2}})
    for bad in ("0", "1,1", "x", ""):
        with pytest.raises(ParamError, match="ablation.folds"):
            parse_folds(bad, five)
    assert parse_folds("all", None) == [] and parse_folds("2,7", None) == [2, 7]  # before the data: the form


def test_the_extractor_is_the_candidate_best_on_the_validation_garments_never_the_test():
    def run(backbone, modality, val_acc, val_loss, test):
        history = pd.DataFrame(
            {
                "epoch": [1, 2],
                **{f"val_{t}_acc": [0.0, val_acc] for t in ("shape", "weight")},
                **{f"val_{t}_loss": [9.0, val_loss] for t in ("shape", "weight")},
                "selected": [False, True],
            }
        )
        confusion = {"shape": ConfusionCounts(TASK_CLASSES["shape"]).add([0], [0 if test else 1])}
        return RunResult(run_spec(backbone, modality, ("shape", "weight")), history, pd.DataFrame(), confusion)

    # the test garments favour alexnet-rgb; the validation garments' cross-entropy favours compact-depth, which
    # is chosen over compact-rgb too, whose accuracy is higher but which is confidently wrong (a colour memorised)
    results = [
        run("alexnet", "rgb", 0.4, 1.5, True),
        run("compact", "depth", 0.5, 1.2, False),
        run("compact", "rgb", 0.55, 13.0, False),
    ]
    assert choose_extractor(results) == ("compact", "depth")
    backbones, modalities = ["compact", "alexnet"], ["depth", "rgb"]
    assert candidate_cells("best", ["compact"], backbones, modalities) == [("compact", "depth"), ("compact", "rgb")]
    assert candidate_cells("alexnet-rgb", ["compact"], backbones, modalities) == [("alexnet", "rgb")]  # fixed
    with pytest.raises(ParamError, match="ablation.select 'vgg16-depth'.*compact-depth, compact-rgb"):
        candidate_cells("vgg16-depth", ["compact"], backbones, modalities)
    with pytest.raises(ParamError, match="ablation.extractors 'vgg16'"):
        candidate_cells("best", ["vgg16"], backbones, modalities)


def test_inference_batches_hold_a_bounded_number_of_pixels():
    """Validation and test passes run 128 frames a batch at the default 64 px and fewer at larger inputs (8 at the
    paper's 256 px), so that they do not set step 3's peak memory; the probabilities are every frame's, in order."""
    from cpdyn.ablation.train import inference_batch, predict_frames

    class Recorder(torch.nn.Module):
        tasks = {"shape": 2}

        def __init__(self):
            super().__init__()
            self.w = torch.nn.Parameter(torch.ones(1))
            self.batches = []

        def forward(self, x):
            self.batches.append(len(x))
            return {"shape": torch.stack([x.mean((1, 2, 3)), -x.mean((1, 2, 3))], 1)}

    assert (inference_batch(64), inference_batch(256), inference_batch(2048)) == (128, 8, 1)
    for side, batches in ((64, [128, 72]), (256, [8, 8, 4])):
        net, x = Recorder(), torch.rand(sum(batches), 1, side, side)
        probs = predict_frames(net, x, "fp32")["shape"]
        assert net.batches == batches and probs.shape == (len(x), 2)
        assert np.array_equal(probs[:, 0] > 0.5, x.mean((1, 2, 3)).numpy() > 0)
