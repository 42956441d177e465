"""The dynamics models that can read motion, and the time-order control that tells whether one does."""

import numpy as np
import pytest
import torch

from cpdyn.dynamics.motion import (
    FrameReadout,
    MotionClassifier,
    SequenceClassifier,
    frame_features,
    frame_probabilities,
    load_motion_model,
    save_motion_model,
    time_orders,
    train_motion_model,
)


def _videos(n: int, ordered: bool, seed: int, frames: int = 20, dims: int = 4):
    """Two classes of videos. ``ordered``: the class is only in the direction of change (features rising or
    falling through the same values, so that one frame, or the set of frames, cannot tell them apart);
    otherwise only in every frame's level (an outline: any frame tells, in any order)."""
    rng = np.random.default_rng(seed)
    features, labels = {}, {}
    t = np.linspace(0, 1, frames)[:, None]
    for i in range(n):
        c = i % 2
        if ordered:
            base = (t if c == 0 else 1 - t) * np.ones(dims)
        else:
            base = np.full((frames, dims), 0.3 if c == 0 else 0.7) + 0.3 * rng.random((frames, 1))
        features[f"v{i:03d}"] = torch.tensor(base + 0.05 * rng.standard_normal((frames, dims)), dtype=torch.float32)
        labels[f"v{i:03d}"] = c
    return features, labels


def _continuous_accuracy(model, videos, order: str, seed: int = 7) -> float:
    """The moving average over all frames fed (step 5's decision at the end of a video)."""
    features, labels = videos
    right = [
        frame_probabilities(model, features[v], time_orders(len(features[v]), seed, i)[order]).mean(0).argmax()
        == labels[v]
        for i, v in enumerate(sorted(features))
    ]
    return float(np.mean(right))


@pytest.mark.parametrize("kind", ["sequence", "motion"])
def test_the_time_order_control_detects_a_model_that_reads_the_order_of_frames(kind):
    train, val, test = _videos(40, True, 0), _videos(10, True, 1), _videos(40, True, 2)
    model, history, epoch = train_motion_model(
        kind, "weight", train, val, hidden=16, epochs=30, lr=3e-3, batch_size=8, seed=0, progress=False
    )
    assert list(history.columns) == ["epoch", "train_loss", "train_acc", "val_loss", "val_acc"] and epoch >= 1
    recorded = _continuous_accuracy(model, test, "recorded")
    assert recorded >= 0.95  # the direction of motion is learnt
    assert recorded - _continuous_accuracy(model, test, "shuffled") >= 0.2  # and lost when time is shuffled
    assert _continuous_accuracy(model, test, "reversed") <= 0.1  # reversed, rising reads as falling


def test_the_control_costs_a_model_of_outlines_nothing():
    train, val, test = _videos(40, False, 0), _videos(10, False, 1), _videos(40, False, 2)
    model, _, _ = train_motion_model(
        "sequence", "weight", train, val, hidden=16, epochs=20, lr=3e-3, batch_size=8, seed=0, progress=False
    )
    recorded = _continuous_accuracy(model, test, "recorded")
    assert recorded >= 0.95
    assert abs(recorded - _continuous_accuracy(model, test, "shuffled")) <= 0.05


def test_training_is_deterministic_and_the_model_round_trips(tmp_path):
    train, val = _videos(12, True, 0), _videos(4, True, 1)
    kwargs = dict(hidden=8, epochs=3, lr=3e-3, batch_size=4, seed=3, progress=False)
    a, history_a, _ = train_motion_model("sequence", "shape", train, val, **kwargs)
    b, history_b, _ = train_motion_model("sequence", "shape", train, val, **kwargs)
    assert history_a.equals(history_b)
    x = train[0]["v000"]
    assert np.array_equal(frame_probabilities(a, x), frame_probabilities(b, x))
    save_motion_model(tmp_path / "m.pt", a, "shape", history_a, 2, {"hidden": 8})
    loaded, state = load_motion_model(tmp_path / "m.pt")
    assert isinstance(loaded, SequenceClassifier) and state["epoch"] == 2
    assert np.allclose(frame_probabilities(loaded, x), frame_probabilities(a, x))


def test_the_frame_readout_is_the_motion_model_blind_to_change():
    torch.manual_seed(0)
    motion = MotionClassifier(6, 5, 8)
    torch.manual_seed(0)
    readout = FrameReadout(6, 5, 8)
    for a, b in zip(motion.state_dict().values(), readout.state_dict().values(), strict=True):
        assert torch.equal(a, b)  # the same layers and initial weights under the same seed
    x = torch.randn(1, 9, 6)
    still = x[:, :1].expand(-1, 9, -1)  # the same frame nine times: no change at all
    assert torch.allclose(readout(x)[0][0, 0], motion(x)[0][0, 0])  # the first frame has no change in either
    assert torch.allclose(readout(still)[0], motion(still)[0])
    assert not torch.allclose(readout(x)[0], motion(x)[0])  # the motion model reads the change, the readout not
    shuffled = x[:, torch.randperm(9)]
    by_frame = {tuple(f.tolist()): y for f, y in zip(x[0], readout(x)[0][0], strict=True)}
    for f, y in zip(shuffled[0], readout(shuffled)[0][0], strict=True):
        assert torch.allclose(by_frame[tuple(f.tolist())], y)  # each frame's output, in any order


def test_the_frame_readout_cannot_learn_a_class_that_is_only_in_the_direction_of_motion():
    train, val, test = _videos(40, True, 0), _videos(10, True, 1), _videos(40, True, 2)
    model, _, _ = train_motion_model(
        "frame", "weight", train, val, hidden=16, epochs=30, lr=3e-3, batch_size=8, seed=0, progress=False
    )
    recorded = _continuous_accuracy(model, test, "recorded")
    assert recorded <= 0.75  # rising and falling pass through the same frames (the motion model: >= 0.95)
    assert recorded == _continuous_accuracy(model, test, "shuffled")  # and the order changes nothing


@pytest.mark.parametrize("cls", [SequenceClassifier, MotionClassifier, FrameReadout])
def test_frame_by_frame_with_the_carried_state_equals_the_whole_video(cls):
    torch.manual_seed(0)
    model = cls(6, 5, 8).eval()
    x = torch.randn(1, 9, 6)
    whole, _ = model(x)
    state, steps = None, []
    for t in range(9):
        logits, state = model(x[:, t : t + 1], state)
        steps.append(logits)
    assert torch.allclose(torch.cat(steps, 1), whole, atol=1e-6)


def test_frame_features_pool_the_maps_to_at_most_three_cells_a_side():
    assert frame_features(torch.rand(4, 8, 3, 3)).shape == (4, 72)
    assert frame_features(torch.rand(4, 8, 7, 7)).shape == (4, 72)
    assert frame_features(torch.rand(4, 8, 1, 1)).shape == (4, 8)


def test_time_orders_shuffle_each_video_its_own_way_and_repeat():
    a, b = time_orders(30, 1, 0), time_orders(30, 1, 1)
    assert sorted(a["shuffled"]) == list(range(30)) and not np.array_equal(a["shuffled"], b["shuffled"])
    assert np.array_equal(a["shuffled"], time_orders(30, 1, 0)["shuffled"])
    assert a["reversed"].tolist() == list(range(29, -1, -1)) and a["recorded"].tolist() == list(range(30))


def test_the_control_puts_each_belief_back_at_the_recorded_time_of_its_last_frame():
    """A model that reads each frame alone gives its recorded-order rows under any order, the paper's windows
    included (each window's row at the recorded time of its last frame)."""
    from cpdyn.config import ContinuousConfig
    from cpdyn.evaluation.predict import _fed_probabilities

    class PerFrame(torch.nn.Module):
        kind = "sequence"

        def forward(self, x, state=None):
            return x[..., :3] * 5.0, state  # each frame's logits from that frame alone

    maps = torch.rand(12, 3, 1, 1)
    cfg = ContinuousConfig(window=3, margin=0.2, patience=3, n_boot=100, precision="fp32", seed=0)
    recorded = _fed_probabilities("sequence", PerFrame(), None, "weight", maps, cfg, None, np.arange(12))
    for name, order in time_orders(12, 0, 3).items():
        fed = _fed_probabilities("sequence", PerFrame(), None, "weight", maps, cfg, None, order)
        assert np.allclose(fed, recorded), name
