"""The streaming predictor gives step 5's numbers, one frame at a time."""

import numpy as np
import pytest
import torch

from cpdyn import config
from cpdyn import continuous as cp
from cpdyn.config import SegmentConfig
from cpdyn.dynamics import feature_cache as fc
from cpdyn.dynamics import train as dy
from cpdyn.frames import TASK_CLASSES
from cpdyn.segmentation.masks import segment_video
from cpdyn.stream import StreamingPredictor
from tests.conftest import REPO
from tests.importing import run_import
from tests.recipes import lstm_config, paper_net
from tests.test_training import _frozen


@pytest.fixture(scope="module")
def trained():
    data, net = _frozen()
    cfg = lstm_config(epochs=1, batch_size=4, lr=1e-3, precision="fp32", seed=3)
    lstms = {
        t: dy.train_lstm(net, t, data.subset("train"), data.subset("val"), cfg, progress=False)[0]
        for t in ("shape", "weight")
    }
    return data, net, lstms


# the decision rule of the test below: a small margin and patience, so that early decisions happen
DECISION = config.ContinuousConfig(window=3, margin=0.05, patience=2, n_boot=100, precision="fp32", seed=0)
SEGMENT = config.load("segment", REPO / "params.yaml")  # step 2's thresholds, for raw frames


def predictor_of(extractors, lstms, **kw):
    """A ``StreamingPredictor`` with the tests' decision and params.yaml's segmentation, unless ``kw`` sets them."""
    return StreamingPredictor(extractors, lstms, **{"decision": DECISION, "segment": SEGMENT, **kw})


def test_streaming_equals_the_continuous_stage_on_whole_sequences(trained):
    data, net, lstms = trained
    predictor = predictor_of({"shape": net, "weight": net}, lstms, decision=DECISION, precision="fp32")
    calls = []
    assert len(predictor.trunks) == 1  # one network serves both tasks
    next(iter(predictor.trunks.values())).register_forward_hook(lambda m, i, o: calls.append(i[0].shape[0]))
    for video in data.videos.video_id[:4]:
        frames = data.inputs[video].decode("cpu")
        predictor.reset()
        calls.clear()
        updates = [predictor.push({"depth": frames[i : i + 1]}) for i in range(len(frames))]
        assert calls == [1] * len(frames)  # one backbone pass per frame, shared by both tasks
        maps = fc.feature_maps(net, frames, "fp32")
        for task in ("shape", "weight"):
            expected = dy.window_probabilities(lstms[task], net, task, maps, 3, "fp32")
            got = np.stack([u.beliefs[task].window_probs for u in updates if u.beliefs[task].window_probs is not None])
            assert got.shape == expected.shape and np.allclose(got, expected, atol=1e-5)
            last = updates[-1].beliefs[task]
            assert last.decision == TASK_CLASSES[task][cp.sequence_decision(expected)]
            assert np.allclose(last.moving_average, cp.moving_average(expected)[-1], atol=1e-6)
            n_early = cp.early_stop(expected, 0.05, 2)
            fired = next(
                (
                    i + 1
                    for i, u in enumerate(u for u in updates if u.beliefs[task].windows)
                    if u.beliefs[task].early_stopped
                ),
                len(expected),
            )
            assert fired == n_early
        assert updates[0].beliefs["shape"].decision is None and updates[2].beliefs["shape"].windows == 1


def test_raw_frames_are_segmented_like_the_pipeline(trained, tmp_path):
    import pandas as pd

    from tests.conftest import make_raw_capture

    _, net, lstms = trained
    src = make_raw_capture(tmp_path / "cap", garments=(("towel", 1),), drops=1, frames=5)
    run_import(src, tmp_path / "imp", progress=False)
    rows = pd.read_csv(tmp_path / "imp" / "manifest.csv")
    p = SegmentConfig(input_px=32, crop="frame")
    seg = segment_video(rows, p, "raw")
    predictor = predictor_of({"shape": net}, {"shape": lstms["shape"]}, precision="fp32", segment=p)
    import cv2

    for i, r in enumerate(rows.itertuples()):
        x = predictor.raw_input(cv2.imread(r.rgb_path), cv2.imread(r.depth_path, cv2.IMREAD_UNCHANGED), "raw")
        assert torch.equal(
            x["depth"][0, 0], torch.from_numpy(np.clip(seg["depth"][i].astype(np.float32) / 4000.0, 0, 1))
        )


def test_play_captures_validates_the_folder_with_the_import_section_of_the_params(trained, tmp_path):
    import dataclasses

    from cpdyn import config
    from cpdyn.errors import CpdynError
    from cpdyn.stream import play_captures
    from tests.conftest import REPO, make_raw_capture

    _, net, lstms = trained
    src = make_raw_capture(tmp_path / "cap", garments=(("towel", 1),), drops=2, frames=5)
    (src / "towel_1" / "move2" / "depth" / "003.png").write_bytes(b"not a png")  # one broken frame
    strict = config.load("import", REPO / "params.yaml")
    assert strict.on_error == "fail"
    p = SegmentConfig(input_px=32, crop="frame")
    predictor = predictor_of(
        {"shape": net}, {"shape": lstms["shape"]}, precision="fp32", segment=p, import_config=strict
    )
    with pytest.raises(CpdynError, match="truncated or corrupt PNG"):
        list(play_captures(predictor, src))
    predictor.import_config = dataclasses.replace(strict, on_error="skip")  # as import.on_error: skip sets it
    played = [(v, row.frame) for v, row, _ in play_captures(predictor, src)]
    assert [f for v, f in played if v == "towel_1_move2"] == [1, 2, 4, 5]  # the broken frame left out
    assert len([f for v, f in played if v == "towel_1_move1"]) == 5
    # one video alone: only its images are read, so the broken frame of the other drop stops nothing
    predictor.import_config = strict
    assert [row.frame for _, row, _ in play_captures(predictor, src, "towel_1_move1")] == [1, 2, 3, 4, 5]
    with pytest.raises(CpdynError, match="video 'towel_1_move9' is not in .*towel_1_move1, towel_1_move2"):
        list(play_captures(predictor, src, "towel_1_move9"))


def _stream_probabilities(predictor, frames, task):
    predictor.reset()
    updates = [predictor.push({"depth": frames[i : i + 1]}) for i in range(len(frames))]
    return np.stack([u.beliefs[task].window_probs for u in updates if u.beliefs[task].window_probs is not None])


@pytest.mark.slow
def test_the_compiled_trunk_gives_the_eager_numbers(trained):
    data, net, lstms = trained
    frames = data.inputs[data.videos.video_id[0]].decode("cpu")
    eager = predictor_of({"shape": net, "weight": net}, lstms, precision="bf16")
    compiled = predictor_of({"shape": net, "weight": net}, lstms, precision="bf16", compile=True)
    for task in ("shape", "weight"):
        assert np.allclose(
            _stream_probabilities(compiled, frames, task), _stream_probabilities(eager, frames, task), atol=1e-3
        )
    # a second input size in the same process compiles its own graph (torch 2.14's dynamic-shape
    # graph failed on channels_last convolutions here)
    from cpdyn.dynamics.paper_lstm import FeatureLSTM

    bigger = torch.nn.functional.interpolate(frames, scale_factor=2)
    side = fc.feature_maps(net, bigger[:1], "fp32").shape[-1]
    lstm = FeatureLSTM(side * side).eval()
    both = [predictor_of({"shape": net}, {"shape": lstm}, precision="bf16", compile=c) for c in (True, False)]
    assert np.allclose(*(_stream_probabilities(p, bigger, "shape") for p in both), atol=1e-3)


def test_tasks_with_different_extractors_stream_separately():
    # shape from an AlexNet, weight from a ResNet18: different map sizes, so two LSTM groups
    from cpdyn.dynamics.paper_lstm import FeatureLSTM

    torch.manual_seed(0)
    nets = {
        "shape": fc.freeze(paper_net("alexnet", "depth", {"shape": 5}, head="32")),
        "weight": fc.freeze(paper_net("resnet18", "depth", {"weight": 3}, head="32")),
    }
    frames = torch.rand(5, 1, 64, 64)
    maps = {t: fc.feature_maps(n, frames, "fp32") for t, n in nets.items()}
    lstms = {t: FeatureLSTM(m.shape[-1] * m.shape[-2]).eval() for t, m in maps.items()}
    predictor = predictor_of(nets, lstms, precision="fp32")
    for task in nets:
        expected = dy.window_probabilities(lstms[task], nets[task], task, maps[task], 3, "fp32")
        assert np.allclose(_stream_probabilities(predictor, frames, task), expected, atol=1e-5)
    assert len(predictor.groups) == 2 and len(predictor.trunks) == 2


def test_stream_with_a_mistyped_params_file_says_so(tmp_path, capsys):
    from cpdyn.cli import main

    assert main(["stream", str(tmp_path), "--model", str(tmp_path), "--params", str(tmp_path / "params.yml")]) == 2
    err = capsys.readouterr().err
    assert "params.yml" in err and "no such params file" in err
