"""Step 4's paper LSTMs of every task and training seed as one stack (``FeatureLSTMStack``, ``train_lstm_stack``):
each member computes and trains bit for bit as it does alone, and an interrupted stack resumes."""

import dataclasses

import pandas as pd
import pytest
import torch

from cpdyn.dynamics import feature_cache as fc
from cpdyn.dynamics import train as dy
from cpdyn.dynamics.lstm_kernel import fused_cell
from cpdyn.dynamics.paper_lstm import FeatureLSTM, FeatureLSTMStack
from tests.test_training import LCFG, _frozen, _moved

pytestmark = pytest.mark.skipif(fused_cell() is None, reason="the stack runs the fused C cell (no C compiler here)")


def test_a_stack_computes_each_members_forward_and_gradients_bit_for_bit():
    torch.manual_seed(0)
    members = [FeatureLSTM(9) for _ in range(3)]
    stack = FeatureLSTMStack(members)
    windows = torch.randn(2, 4, 3, 5, 3, 3)  # two batches of 4 windows, 3 frames, 5 channels, 3 x 3 maps
    reads = (0, 1, 0)  # the first and the third member read the first batch
    pred = stack(windows, reads)
    assert pred.shape == (3, 4, 5, 3, 3)
    (pred * torch.arange(pred.numel()).view(pred.shape).sin()).sum().backward()
    for m, (lstm, r) in enumerate(zip(members, reads, strict=True)):
        alone = lstm(windows[r])
        assert torch.equal(pred[m], alone)
        (alone * torch.arange(pred.numel()).view(pred.shape)[m].sin()).sum().backward()
        for name in FeatureLSTMStack.NAMES:
            assert torch.equal(getattr(stack, name).grad[m], getattr(lstm.lstm, name).grad), (m, name)
        assert all(torch.equal(a, b) for a, b in zip(stack.member(m).state_dict().values(), lstm.state_dict().values()))
    with pytest.raises(ValueError, match="one size"):
        FeatureLSTMStack([FeatureLSTM(9), FeatureLSTM(16)])


def _caches(data, net):
    return {s: fc.cache_features(net, data.subset(s), "fp32", progress=False) for s in ("train", "val")}


def test_a_stack_of_tasks_and_seeds_trains_what_each_trains_alone():
    data, net = _frozen("compact")  # feature maps on which the LSTM learns
    cfg = dataclasses.replace(LCFG, seeds=2, epochs=3, step_size=2)  # the learning rate steps down once
    caches = _caches(data, net)
    train, val = data.subset("train"), data.subset("val")
    stacked = dy.train_lstm_stack(
        net, ("shape", "weight"), train, val, cfg, caches["train"], caches["val"], progress=False
    )
    assert sorted(stacked) == [(t, s) for t in ("shape", "weight") for s in cfg.seed_list()]
    for (task, seed), (lstm, history) in stacked.items():
        alone, alone_history = dy.train_lstm(
            net, task, train, val, dataclasses.replace(cfg, seed=seed), progress=False,
            train_cache=caches["train"], val_cache=caches["val"],
        )  # fmt: skip
        pd.testing.assert_frame_equal(history, alone_history, check_exact=True)
        assert all(torch.equal(a, b) for a, b in zip(lstm.state_dict().values(), alone.state_dict().values()))
        assert not lstm.training and _moved(lstm, seed) > 1e-3
    # the members differ: their seeds' initial weights and batches
    first, second = (stacked[("shape", s)][0].lstm.weight_hh_l0 for s in cfg.seed_list())
    assert not torch.equal(first, second)


def test_an_interrupted_stack_resumes_to_the_uninterrupted_run(tmp_path, monkeypatch):
    data, net = _frozen("compact")
    cfg = dataclasses.replace(LCFG, seeds=2)
    caches = _caches(data, net)
    args = (net, ("shape",), data.subset("train"), data.subset("val"), cfg, caches["train"], caches["val"])
    full = dy.train_lstm_stack(*args, progress=False)
    ckpt = tmp_path / "lstm_stack.pt"
    dy.train_lstm_stack(*args, ckpt, {"run": 1}, progress=False, stop_after_epoch=1)
    epochs = []
    real_epoch = dy._stack_epoch
    monkeypatch.setattr(dy, "_stack_epoch", lambda *a, **k: epochs.append(k["epoch"]) or real_epoch(*a, **k))
    resumed = dy.train_lstm_stack(*args, ckpt, {"run": 1}, progress=False)
    assert sorted(set(epochs)) == list(range(2, cfg.epochs + 1))  # it went on after the saved epoch
    for member, (lstm, history) in full.items():
        pd.testing.assert_frame_equal(resumed[member][1], history, check_exact=True)
        assert all(
            torch.equal(a, b) for a, b in zip(resumed[member][0].state_dict().values(), lstm.state_dict().values())
        )
    # other run params: the checkpoint is not resumed, the run trains afresh to the same numbers
    again = dy.train_lstm_stack(*args, ckpt, {"run": 2}, progress=False)
    assert all(again[m][1].equals(h) for m, (_, h) in full.items())
