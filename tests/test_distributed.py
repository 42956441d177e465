"""torchrun with 2 CPU processes (Gloo, DDP) matches one process with the same global batch: step 3's classifier
and step 4's models beside the paper's LSTM (one by one and as stacks of seeds)."""

import os
import subprocess
import sys

import pytest
import torch

from tests.conftest import REPO

SCRIPT = r"""
import sys, torch
sys.path.insert(0, {repo!r})
from tests.test_training import toy_videos
from tests.recipes import paper_net, train_config
from cpdyn.ablation.train import train_classifier
from cpdyn.training import dist_info
if "--single" not in sys.argv:
    torch.distributed.init_process_group("gloo")
torch.set_num_threads(1)
data = toy_videos(frames=8)  # 10 training videos x 8 frames = 80 frames: 5 global batches of 16
net = paper_net("alexnet", "depth", {{"shape": 5, "weight": 3}}, head="16", seed=11)
cfg = train_config(epochs=2, batch_size=16, lr=0.01, momentum=0.9, optimiser="sgd", precision="fp32", seed=5)
history = train_classifier(net, data.subset("train"), data.subset("val"), cfg, progress=False)
rank, world = dist_info()
if rank == 0:
    torch.save({{"state": net.state_dict(), "history": history.to_dict("list"), "world": world}}, sys.argv[1])
if world > 1:
    torch.distributed.destroy_process_group()
"""

# step 4's models that read per-frame features, one by one and as a stack of two seeds; the videos are of two
# lengths, so the two processes' halves of a batch hold different numbers of frames
MOTION_SCRIPT = r"""
import sys, torch
sys.path.insert(0, {repo!r})
from tests.test_stacked import _features
from cpdyn.dynamics.motion import train_motion_model
from cpdyn.dynamics.stacked import train_motion_stack
from cpdyn.training import dist_info
if "--single" not in sys.argv:
    torch.distributed.init_process_group("gloo")
torch.set_num_threads(1)
train, val = _features(1, 16, 5), _features(2, 8, 5)  # 16 videos: 2 global batches of 8 an epoch
recipe = dict(hidden=8, epochs=3, lr=0.01, batch_size=8, progress=False)
out = {{}}
kept = lambda model, history, epoch: {{"state": model.state_dict(), "history": history.to_dict("list"), "epoch": epoch}}
for kind in ("sequence", "motion", "frame"):
    out[kind] = kept(*train_motion_model(kind, "shape", train, val, seed=3, **recipe))
for kind in ("sequence", "frame"):
    stack = train_motion_stack(kind, "shape", train, val, seeds=(3, 4), **recipe)
    out.update({{f"{{kind}} stack {{seed}}": kept(*trained) for seed, trained in zip((3, 4), stack)}})
rank, world = dist_info()
if rank == 0:
    torch.save({{"models": out, "world": world}}, sys.argv[1])
if world > 1:
    torch.distributed.destroy_process_group()
"""

# step 4's paper LSTMs of two tasks and two seeds as one stack, on a frozen extractor trained before the process
# group starts (the same in both runs); 5 training videos of 7 frames: 20 windows, 5 global batches of 4
LSTM_SCRIPT = r"""
import dataclasses, sys, torch
sys.path.insert(0, {repo!r})
from tests.test_training import CFG, LCFG, _moved, _net, toy_videos
from cpdyn.ablation.train import train_classifier
from cpdyn.config import TrainConfig
from cpdyn.dynamics import feature_cache as fc
from cpdyn.dynamics.train import train_lstm_stack
from cpdyn.training import dist_info
torch.set_num_threads(1)
data, net = toy_videos(frames=7), _net(backbone="compact")  # 48 x 2 x 2 feature maps: the LSTM learns on them
one_epoch = TrainConfig(**{{**CFG.__dict__, "epochs": 1}})
train_classifier(net, data.subset("train"), data.subset("val"), one_epoch, progress=False)
fc.freeze(net)
caches = {{s: fc.cache_features(net, data.subset(s), "fp32", progress=False) for s in ("train", "val")}}
if "--single" not in sys.argv:
    torch.distributed.init_process_group("gloo")
cfg = dataclasses.replace(LCFG, seeds=2, epochs=2)
stack = train_lstm_stack(net, ("shape", "weight"), data.subset("train"), data.subset("val"), cfg, caches["train"],
                         caches["val"], progress=False)
out = {{
    f"{{t}} {{s}}": {{"state": m.state_dict(), "history": h.to_dict("list"), "moved": _moved(m, s)}}
    for (t, s), (m, h) in stack.items()
}}
rank, world = dist_info()
if rank == 0:
    torch.save({{"models": out, "world": world}}, sys.argv[1])
if world > 1:
    torch.distributed.destroy_process_group()
"""

TOLERANCE = 1e-4  # max abs difference of any weight after 2 epochs (float sums in another order)


def _single_and_torchrun(tmp_path, script_text: str, port: int) -> tuple[dict, dict]:
    """``script_text`` run in one process and under ``torchrun --nproc_per_node 2``: what rank 0 saved of each."""
    script = tmp_path / "train_tiny.py"
    script.write_text(script_text.format(repo=str(REPO)))
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    single = subprocess.run(
        [sys.executable, str(script), str(tmp_path / "single.pt"), "--single"],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert single.returncode == 0, single.stderr[-3000:]
    ddp = subprocess.run(
        [
            sys.executable,
            "-m",
            "torch.distributed.run",
            "--nproc_per_node",
            "2",
            "--master_port",
            str(port),
            str(script),
            str(tmp_path / "ddp.pt"),
        ],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert ddp.returncode == 0, ddp.stderr[-3000:]
    a, b = torch.load(tmp_path / "single.pt"), torch.load(tmp_path / "ddp.pt")
    assert a["world"] == 1 and b["world"] == 2
    return a, b


def _weight_gap(a: dict, b: dict) -> float:
    return max((a[k].float() - b[k].float()).abs().max().item() for k in a)


@pytest.mark.slow
def test_torchrun_two_processes_match_one(tmp_path):
    a, b = _single_and_torchrun(tmp_path, SCRIPT, 29517)
    diff = _weight_gap(a["state"], b["state"])
    moved = max((a["state"][k].float() - torch.zeros(1)).abs().max().item() for k in a["state"])
    assert moved > 0 and diff < TOLERANCE, diff
    for key in ("train_loss", "train_shape_acc", "val_shape_acc"):
        assert torch.allclose(torch.tensor(a["history"][key]), torch.tensor(b["history"][key]), atol=1e-4), key


@pytest.mark.slow
def test_step_4s_motion_models_under_torchrun_match_one_process(tmp_path):
    """Each process trains on its half of every batch, DDP averages the gradients with each half weighed by its
    frames, and the training tallies are summed over the processes: the models and their histories are the
    one-process run's (before, each process trained on its half alone, and rank 0's model was kept)."""
    a, b = _single_and_torchrun(tmp_path, MOTION_SCRIPT, 29518)
    assert set(a["models"]) == set(b["models"]) and len(a["models"]) == 7
    for name, one in a["models"].items():
        two = b["models"][name]
        assert _weight_gap(one["state"], two["state"]) < TOLERANCE, name
        assert one["epoch"] == two["epoch"], name
        for key in ("train_loss", "train_acc", "val_loss", "val_acc"):
            assert torch.allclose(torch.tensor(one["history"][key]), torch.tensor(two["history"][key]), atol=1e-5), (
                f"{name}: {key}"
            )


@pytest.mark.slow
def test_step_4s_lstm_stack_under_torchrun_matches_one_process(tmp_path):
    """The stack of the paper's LSTMs under DDP: each process trains on its half of every seed's batch, and the
    members and their histories are the one-process run's."""
    a, b = _single_and_torchrun(tmp_path, LSTM_SCRIPT, 29519)
    assert sorted(a["models"]) == sorted(b["models"]) == ["shape 3", "shape 4", "weight 3", "weight 4"]
    for name, one in a["models"].items():
        two = b["models"][name]
        assert _weight_gap(one["state"], two["state"]) < TOLERANCE, name
        assert one["moved"] > 1e-3, name  # it learned: the two runs agree on a moving model
        for key in ("train_loss", "train_acc", "val_loss", "val_acc", "val_mse_per_element"):
            assert torch.allclose(
                torch.tensor(one["history"][key]), torch.tensor(two["history"][key]), rtol=1e-4, atol=1e-5
            ), f"{name}: {key}"
