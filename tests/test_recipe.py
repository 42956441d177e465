"""The training recipe of step 3: augmentation, garment-relative depth, best-epoch selection, the learning curve."""

import dataclasses

import numpy as np
import pandas as pd
import pytest
import torch

from cpdyn import config
from cpdyn.ablation.outputs import save_model
from cpdyn.ablation.train import evaluate, train_classifier, training_subset
from cpdyn.augment import Augment, augment_batch, batch_generator
from cpdyn.frames import GARMENT_DEPTH_RANGE, drop_number, garment_relative_depth, video_input
from cpdyn.models import load_model
from cpdyn.params_schema import parse_folds, parse_learning_curve
from tests.recipes import lstm_config, paper_net, run_spec, train_config
from tests.test_training import CFG, _net, toy_videos


def _frames(n=4, side=24, seed=0):
    rng = np.random.default_rng(seed)
    x = np.zeros((n, 1, side, side), np.float32)
    x[:, :, 5:19, 8:14] = rng.uniform(0.3, 0.9, (n, 1, 14, 6))
    return torch.from_numpy(x)


def test_augmentation_keeps_shapes_is_seeded_and_is_the_identity_at_zero_strength():
    x = _frames()
    aug = Augment(rotate_deg=30, flip=True, scale=0.2, depth_noise=0.02)
    a = augment_batch(x, aug, batch_generator(1, 2, 3), depth=True)
    b = augment_batch(x, aug, batch_generator(1, 2, 3), depth=True)
    c = augment_batch(x, aug, batch_generator(1, 2, 4), depth=True)
    assert a.shape == x.shape and a.dtype == x.dtype
    assert torch.equal(a, b) and not torch.equal(a, c)
    assert augment_batch(x, Augment(), batch_generator(1, 2, 3), depth=True) is x
    assert (a >= 0).all() and (a <= 1).all()
    assert (a == 0).any() and (a[:, :, 0, 0] == 0).all()  # the corners, far from the garment, stay background
    noisy = augment_batch(x, Augment(depth_noise=0.02), batch_generator(1, 2, 3), depth=True)
    assert torch.equal(noisy == 0, x == 0) and not torch.equal(noisy, x)  # noise on the garment, never the background


def test_augmentation_samples_nearest_and_flip_alone_mirrors():
    x = _frames()
    warped = augment_batch(x, Augment(rotate_deg=25, scale=0.15), batch_generator(0, 1, 0), depth=True)
    assert set(np.unique(warped.numpy())) <= set(np.unique(x.numpy())) | {0.0}  # no value invented by blending
    flipped = augment_batch(x, Augment(flip=True), batch_generator(0, 1, 0), depth=False)
    for k in range(len(x)):
        assert torch.equal(flipped[k], x[k]) or torch.equal(flipped[k], torch.flip(x[k], dims=[-1]))
    assert any(not torch.equal(flipped[k], x[k]) for k in range(len(x)))
    with pytest.raises(ValueError):
        Augment(scale=1.5)


def test_garment_relative_depth_centres_the_garment_and_ignores_its_distance():
    d = np.zeros((2, 8, 8), np.uint16)
    d[0, 2:6, 2:6] = 1500
    d[0, 2, 2] = 1410  # nearer by 90 mm
    rel = garment_relative_depth(d, 4000.0)
    assert rel[0, 3, 3] == pytest.approx(0.5)
    assert rel[0, 2, 2] == pytest.approx(0.5 + 90 / (GARMENT_DEPTH_RANGE * 4000))
    assert (rel[0][d[0] == 0] == 0).all() and (rel[1] == 0).all()  # background and an empty frame stay 0
    further = np.where(d > 0, d + 700, 0).astype(np.uint16)
    assert np.allclose(garment_relative_depth(further, 4000.0), rel)  # the same garment 70 cm further away
    x = video_input({"depth": d}, "depth", 16, "garment")
    assert x.shape == (2, 1, 8, 8) and torch.allclose(x[:, 0], torch.from_numpy(rel))
    assert torch.allclose(video_input({"depth": d}, "depth", 16, "paper")[0, 0, 3, 3], torch.tensor(1500 / 4000))


def test_best_epoch_selection_keeps_the_weights_of_the_best_validation_epoch():
    data = toy_videos(drops=3)
    cfg = dataclasses.replace(CFG, epochs=5, lr=3e-3, select_epoch="best")
    net = _net()
    history = train_classifier(net, data.subset("train"), data.subset("val"), cfg, progress=False)
    score = history[["val_shape_acc", "val_weight_acc"]].mean(axis=1)
    chosen = history[history["selected"]]
    assert len(chosen) == 1 and chosen["epoch"].iloc[0] == history["epoch"].iloc[int(np.argmax(score.to_numpy()))]
    vx, vlabels, _ = data.subset("val").frames()
    again = evaluate(net, vx, vlabels, cfg.precision)
    assert again["shape_acc"] == pytest.approx(chosen["val_shape_acc"].iloc[0])
    assert again["weight_acc"] == pytest.approx(chosen["val_weight_acc"].iloc[0])
    last = train_classifier(
        _net(), data.subset("train"), data.subset("val"), dataclasses.replace(cfg, select_epoch="last"), progress=False
    )
    assert last["selected"].iloc[-1] and last["selected"].sum() == 1
    with pytest.raises(ValueError):
        dataclasses.replace(cfg, select_epoch="first")


@pytest.mark.slow  # 2.5 s: test_training's determinism tests cover the loop in make test-fast
def test_training_with_augmentation_is_deterministic():
    data = toy_videos()
    cfg = dataclasses.replace(
        CFG, epochs=2, augment_rotate_deg=20, augment_flip=True, augment_scale=0.1, augment_depth_noise=0.01
    )
    h1 = train_classifier(_net(), data.subset("train"), data.subset("val"), cfg, progress=False)
    h2 = train_classifier(_net(), data.subset("train"), data.subset("val"), cfg, progress=False)
    pd.testing.assert_frame_equal(h1, h2)
    h0 = train_classifier(_net(), data.subset("train"), data.subset("val"), CFG, progress=False)
    assert not np.isclose(h1["train_loss"].iloc[0], h0["train_loss"].iloc[0])


def test_learning_curve_keeps_the_first_training_drops_of_each_garment():
    data = toy_videos(drops=12)
    assert drop_number("pant_2_move10") == 10
    sub = training_subset(data, train_drops=2, frame_stride=1, test_stride=1)
    train = sub.videos[sub.videos["split"] == "train"]
    assert train.groupby("garment").size().eq(2).all()
    assert set(train["video_id"].map(drop_number)) == {1, 2}  # move1, move2: not move1, move10
    assert (sub.videos["split"] != "train").sum() == (data.videos["split"] != "train").sum()  # every val and test video
    strided = training_subset(data, train_drops=0, frame_stride=3, test_stride=1)
    vid = train["video_id"].iloc[0]
    floats = lambda frames: frames.decode("cpu")
    assert torch.equal(floats(strided.inputs[vid]), floats(data.inputs[vid])[::3])
    val_vid = data.videos.loc[data.videos["split"] == "val", "video_id"].iloc[0]
    assert torch.equal(floats(strided.inputs[val_vid]), floats(data.inputs[val_vid])[::3])  # validation is strided
    test_vid = data.videos.loc[data.videos["split"] == "test", "video_id"].iloc[0]
    assert torch.equal(floats(strided.inputs[test_vid]), floats(data.inputs[test_vid]))  # test frames stay whole
    assert parse_learning_curve("4,2") == [2, 4] and parse_learning_curve("") == []
    for bad in ("0", "two", "-1,2"):
        with pytest.raises(ValueError):
            parse_learning_curve(bad)
    spec = run_spec("alexnet", "depth", ("shape",), train_drops=2, frame_stride=2)
    assert spec.name == "alexnet-depth-shape-fold1-drops2-stride2-seed42"


def test_paired_difference_of_continuous_and_single_frame():
    from cpdyn.continuous import paired_difference

    seq = pd.DataFrame({"video_id": ["a", "b", "c", "d"], "actual": ["x"] * 4, "predicted": ["x", "x", "y", "x"]})
    frames = pd.DataFrame(
        {"video_id": list("aabbccdd"), "actual": ["x"] * 8, "predicted": ["x", "y", "y", "y", "y", "y", "x", "x"]}
    )
    out = paired_difference(seq, frames, n_boot=500, seed=1)
    assert out["continuous_minus_single"] == pytest.approx(np.mean([1 - 0.5, 1 - 0, 0 - 0, 1 - 1]))
    lo, hi = out["continuous_minus_single_ci95"]
    assert lo <= out["continuous_minus_single"] <= hi and lo >= -1 and hi <= 1
    with pytest.raises(ValueError):
        paired_difference(seq, frames[frames.video_id != "d"], n_boot=100, seed=0)


def test_the_moving_average_of_single_frames_is_the_lstms_baseline():
    from cpdyn.continuous import frame_moving_average

    classes = ("x", "y")
    seq = pd.DataFrame({"video_id": ["a", "b", "c"], "actual": ["x"] * 3, "predicted": ["x", "y", "x"]})
    # a: frames say x; b: y early then x (the MA's mean of MA_1..MA_N weights early frames: y wins); c: y
    p_x = {"a": [0.9, 0.8, 0.7], "b": [0.1, 0.1, 0.9], "c": [0.2, 0.3, 0.4]}
    frames = pd.DataFrame(
        [
            {"video_id": v, "frame_index": i, "p_x": px, "p_y": 1 - px}
            for v, ps in p_x.items()
            for i, px in reversed(list(enumerate(ps)))  # out of order: sorted by frame_index
        ]
    )
    out = frame_moving_average(seq, frames, classes, n_boot=500, seed=1)
    assert out["frame_ma_acc"] == pytest.approx(1 / 3, abs=1e-4)  # a right; b and c read as y (rounded to 4 places)
    assert out["continuous_minus_frame_ma"] == pytest.approx(np.mean([1 - 1, 0 - 0, 1 - 0]), abs=1e-4)
    lo, hi = out["continuous_minus_frame_ma_ci95"]
    assert lo <= out["continuous_minus_frame_ma"] <= hi and lo >= -1 and hi <= 1
    with pytest.raises(ValueError, match="rerun the ablation stage"):
        frame_moving_average(seq, frames[frames.video_id != "c"], classes, n_boot=100, seed=0)


@pytest.mark.slow  # 2.2 s
def test_the_pool_param_sizes_the_head_and_survives_saving(tmp_path):
    from cpdyn.dynamics.frozen_head import frozen_classifier
    from cpdyn.errors import CpdynError
    from cpdyn.params_schema import parse_pool

    x = torch.rand(2, 1, 64, 64)
    paper = paper_net("alexnet", "depth", {"shape": 5}, head="8", pool="backbone")
    small = paper_net("alexnet", "depth", {"shape": 5}, head="8", pool="3")
    fmap = small.features(x)
    assert fmap.shape[1:] == (256, 3, 3)  # at 64 px the depth trunk's map is 3 x 3 ...
    assert paper.heads["shape"][0].in_features == 9216 and small.heads["shape"][0].in_features == 2304
    assert torch.equal(small.pool(fmap), fmap)  # ... so pool 3 passes it through, where 6 x 6 copies each cell 4 times
    assert torch.equal(torch.flatten(paper.pool(fmap), 1).view(2, 256, 36)[:, :, 0], fmap[:, :, 0, 0])
    rgb = paper_net("alexnet", "rgb", {"weight": 3}, head="8", pool="3")
    assert rgb.heads["weight"][0].in_features == 256 * 9
    resnet = paper_net("resnet18", "depth", {"weight": 3}, head="8", pool="3")
    assert resnet.heads["weight"][0].in_features == 512  # ResNet keeps its global pooling
    with torch.no_grad():  # the frozen classifier folds this pooling too
        folded = frozen_classifier(small.eval(), "shape", tuple(fmap.shape[1:]))
        assert torch.allclose(folded(fmap), small.classify(fmap, "shape"), atol=1e-5)
    spec = run_spec("alexnet", "depth", ("shape",), head="8", pool="3")
    save_model(tmp_path / "m.pt", small, spec, train_config(), {}, pd.DataFrame({"epoch": [1]}))
    back, _ = load_model(tmp_path / "m.pt")
    assert back.pool_spec == "3" and torch.equal(back(x)["shape"], small.eval()(x)["shape"])
    assert parse_pool(6) == "6"
    for bad in ("0", "16", "max", ""):
        with pytest.raises(CpdynError, match="ablation.pool"):
            parse_pool(bad)


def test_params_out_of_range_are_cpdyn_errors_that_name_the_key():
    from cpdyn.errors import CpdynError

    for call, key in (
        (lambda: config.load("ablation", overrides={"networks": "bogus"}), "ablation.networks"),
        (lambda: lstm_config(scheme="bogus"), "lstm.scheme"),
        (lambda: parse_folds("7", {"pant": {1, 2, 3, 4}}), "ablation.folds"),
        (lambda: train_config(select_epoch="first"), "ablation.select_epoch"),
        (lambda: Augment(rotate_deg=-1), "ablation.augment_"),
    ):
        with pytest.raises(CpdynError, match=key) as err:
            call()
        assert isinstance(err.value, ValueError)  # code that checks values still catches a ValueError
