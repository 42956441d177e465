"""Step 4's stacks: the seeds (and, for the paper's LSTM, the tasks) of one model kind trained as one batched
network equal the models trained one by one, within float rounding; a stack resumes from its checkpoint."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import torch

from cpdyn.dynamics import feature_cache as fc
from cpdyn.dynamics import stacked_ops as ops
from cpdyn.dynamics import train as dy
from cpdyn.dynamics.motion import build_model, frame_features, train_motion_model
from cpdyn.dynamics.registry import DYNAMICS_MODELS
from cpdyn.dynamics.stacked import Stack, train_motion_stack
from tests.recipes import lstm_config
from tests.test_training import _frozen

TOL = {"atol": 2e-5, "rtol": 1e-4}


def test_the_stacked_gru_computes_torchs_gru():
    torch.manual_seed(0)
    grus = [torch.nn.GRU(6, 5, batch_first=True) for _ in range(3)]
    x = torch.randn(3, 4, 7, 6)
    p = {k: torch.stack([g.state_dict()[k] for g in grus]) for k in grus[0].state_dict()}
    out = ops.gru(x, p["weight_ih_l0"], p["weight_hh_l0"], p["bias_ih_l0"], p["bias_hh_l0"])
    for m, g in enumerate(grus):
        torch.testing.assert_close(out[m], g(x[m])[0], **TOL)


def test_a_stacked_linear_layer_is_each_models_whichever_product_it_runs():
    torch.manual_seed(2)
    x, w, b = torch.randn(3, 5, 7), torch.randn(3, 4, 7), torch.randn(3, 4)
    expected = torch.stack([x[m] @ w[m].T + b[m] for m in range(3)])
    torch.testing.assert_close(ops.linear(x, w, b), expected, **TOL)  # one batched product
    big = torch.randn(3, 1 + ops.PER_MODEL_PRODUCTS // (7 * 4), 7)
    torch.testing.assert_close(ops.linear(big, w, b), torch.stack([big[m] @ w[m].T + b[m] for m in range(3)]), **TOL)


STACKED_KINDS = [
    k for k, m in DYNAMICS_MODELS.items() if not m.reference and hasattr(m.network_class(), "stacked_forward")
]


def test_the_default_models_have_a_stacked_form():
    assert {"sequence", "frame"} <= set(STACKED_KINDS)  # motion trains one seed after another (motion.py)


@pytest.mark.parametrize("kind", STACKED_KINDS)
def test_a_stacked_model_computes_each_members_forward(kind):
    torch.manual_seed(1)
    members = [build_model(kind, 8, 3, 6) for _ in range(3)]
    for m in members:
        m.norm.fit(torch.randn(20, 8) * 2 + 1)
    stack = Stack(members, type(members[0]).stacked_forward)
    x = torch.randn(3, 2, 5, 8)
    logits = stack(x)
    for m, model in enumerate(members):
        torch.testing.assert_close(logits[m], model(x[m])[0], **TOL)


def _features(seed: int, videos: int, classes: int, frames=(6, 9)) -> tuple[dict, dict]:
    """Per video ``[T, 8]`` features (videos of two lengths) and a class; each class shifts the features."""
    rng = np.random.default_rng(seed)
    features, labels = {}, {}
    for v in range(videos):
        y = v % classes
        t = frames[v % len(frames)]
        features[f"v{v:02d}"] = torch.from_numpy(rng.normal(y, 1.0, (t, 8)).astype(np.float32))
        labels[f"v{v:02d}"] = y
    return features, labels


@pytest.mark.parametrize("kind", STACKED_KINDS)
def test_a_stack_of_seeds_trains_what_each_seed_trains_alone(kind):
    train, val = _features(0, 12, 3), _features(1, 6, 3)
    recipe = {"hidden": 6, "epochs": 4, "lr": 1e-2, "batch_size": 4}
    seeds = (11, 12, 13)
    stacked = train_motion_stack(kind, "weight", train, val, seeds=seeds, **recipe, progress=False)
    for seed, (model, history, epoch) in zip(seeds, stacked, strict=True):
        alone, alone_history, alone_epoch = train_motion_model(
            kind, "weight", train, val, seed=seed, **recipe, progress=False
        )
        assert epoch == alone_epoch
        pd.testing.assert_frame_equal(history, alone_history, atol=1e-5, rtol=1e-4)
        for (name, a), b in zip(model.state_dict().items(), alone.state_dict().values(), strict=True):
            torch.testing.assert_close(a, b, **TOL, msg=f"{kind} seed {seed}: {name}")
    # the seeds trained differently: initial weights and data order are the seed's
    first, second = (next(iter(m.parameters())) for m, _, _ in stacked[:2])
    assert not torch.equal(first, second)


def test_the_motion_inputs_are_the_pooled_feature_maps():
    maps = torch.randn(4, 6, 5, 5)
    assert frame_features(maps).shape == (4, 6 * 9)


def test_a_model_without_a_stacked_form_trains_one_seed_after_another(tmp_path):
    from cpdyn import stage_files as files
    from cpdyn.dynamics import registry
    from tests.test_model_registry import TOY

    registry.register(TOY)
    try:
        data, net = _frozen()
        cfg = lstm_config(models="paper,toy", epochs=1, batch_size=4, sequence_epochs=2, seeds=2, seed=3)
        cache = {s: fc.cache_features(net, data.subset(s), "fp32", progress=False) for s in ("train", "val")}
        out = dy._train_stacks(
            {"shape": net}, {"shape": data}, {"shape": cache}, {"shape": {"code": "t"}}, cfg, tmp_path, False
        )
        inputs = dy.motion_inputs(data, cache, "shape")
        recipe = {k.removeprefix("sequence_"): v for k, v in registry.recipe_of(cfg, "toy").items() if k != "seed"}
        for seed in (3, 4):
            toy = out["shape"][seed].models["toy"]
            alone, history, epoch = train_motion_model(
                "toy", "shape", inputs["train"], inputs["val"], seed=seed, **recipe, progress=False
            )
            assert epoch == toy.epoch and history.equals(toy.history)
            assert all(torch.equal(a, b) for a, b in zip(alone.state_dict().values(), toy.model.state_dict().values()))
            assert TOY.file(files.seed_dir(tmp_path, seed, 3), "shape").is_file()  # its own checkpoint per seed
        assert dy.motion_stack_file(tmp_path, "frame", "shape").exists() is False  # frame is not in lstm.models
        assert TOY.file(tmp_path, "shape").is_file()
        # the one stack is the paper's LSTMs' (every task and seed); the toy's seeds trained one after another
        assert [p.name for p in tmp_path.glob("*_stack.pt")] == [dy.lstm_stack_file(tmp_path, ("shape",)).name]
    finally:
        del registry.DYNAMICS_MODELS[TOY.name]
