"""A cell whose finished checkpoint is refused (a pickle payload written over it) trains again from scratch and
gives, byte for byte, the predictions of the first run: the resume keyed on params, data and code holds."""

import pickle

import numpy as np
import pandas as pd
import pytest

from cpdyn import ablation as ab
from cpdyn import config
from cpdyn.ablation.outputs import write_predictions
from cpdyn.checkpoints import load_checkpoint
from cpdyn.frames import garment_numbers
from tests.conftest import REPO

GARMENTS = [f"{s}_{n}" for s in ("pant", "towel") for n in (1, 2, 3)]


def segmented_videos(tmp_path, frames=6, side=32):
    rng = np.random.default_rng(0)
    seg = tmp_path / "segment"
    seg.mkdir()
    rows = []
    for g in GARMENTS:
        vid = f"{g}_move1"
        depth = rng.integers(800, 1600, (frames, side, side)).astype(np.uint16)
        mask = np.zeros((frames, side, side), bool)
        mask[:, 8:24, 8:24] = True
        depth[~mask] = 0
        rgb = rng.integers(0, 255, (frames, side, side, 3)).astype(np.uint8)
        np.savez(seg / f"{vid}.npz", depth=depth, rgb=rgb, mask=mask, frame=np.arange(1, frames + 1))
        shape = g.split("_")[0]
        rows.append(
            {"video_id": vid, "garment": g, "shape": shape, "weight_class": "light" if shape == "towel" else "heavy"}
        )
    pd.DataFrame(rows).to_csv(tmp_path / "videos.csv", index=False)
    return tmp_path / "videos.csv", seg


class _Payload:
    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (open, (str(self.marker), "w"))


def test_a_refused_checkpoint_retrains_to_the_first_runs_predictions_byte_for_byte(tmp_path):
    videos_csv, segment_dir = segmented_videos(tmp_path)
    overrides = {"backbones": "alexnet", "extractors": "alexnet", "modalities": "depth", "epochs": 2}
    overrides |= {"grid_frame_stride": 2, "grid_epochs": 1}
    overrides |= {"frame_stride": 2, "folds": "1", "learning_curve": "", "head": "16", "batch_size": 4, "seeds": 1}
    cfg = config.load("ablation", REPO / "params.yaml", overrides)
    checkpoints = tmp_path / "checkpoints"

    def run(name):
        grid, extractor, _, _, _ = ab.train_cells(
            cfg,
            ab.plan(cfg, garment_numbers(videos_csv)),
            videos_csv=videos_csv,
            segment_dir=segment_dir,
            checkpoint_dir=checkpoints,
            progress=False,
            device="cpu",
        )
        write_predictions(tmp_path / name, grid, extractor)
        return (tmp_path / name).read_bytes()

    first = run("first.csv")
    finished = sorted(checkpoints.glob("*.done.pt"))
    assert len(finished) == 2  # the grid's cell and the extractor's run
    marker = tmp_path / "payload-ran"
    finished[0].write_bytes(pickle.dumps(_Payload(marker)))
    with pytest.warns(UserWarning, match="cannot be read"):
        again = run("again.csv")  # one cell refused and retrained, the other read back from its checkpoint
    assert not marker.exists()  # nothing of the payload ran
    assert again == first
    assert load_checkpoint(finished[0])["predictions"]  # the retrain wrote a real checkpoint over the payload
