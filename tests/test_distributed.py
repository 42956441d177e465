"""torchrun with 2 CPU processes (Gloo, DDP) matches one process with the same global batch."""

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

TOLERANCE = 1e-4  # max abs difference of any weight after 2 epochs (float sums in another order)


@pytest.mark.slow
def test_torchrun_two_processes_match_one(tmp_path):
    script = tmp_path / "train_tiny.py"
    script.write_text(SCRIPT.format(repo=str(REPO)))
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
            "29517",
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
    diff = max((a["state"][k] - b["state"][k]).abs().max().item() for k in a["state"])
    moved = max((a["state"][k].float() - torch.zeros(1)).abs().max().item() for k in a["state"])
    assert moved > 0 and diff < TOLERANCE, diff
    for key in ("train_loss", "train_shape_acc", "val_shape_acc"):
        assert torch.allclose(torch.tensor(a["history"][key]), torch.tensor(b["history"][key]), atol=1e-4), key
