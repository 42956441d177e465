"""A cell whose finished checkpoint is refused (a pickle payload written over it) trains again from scratch and
gives, byte for byte, the predictions of the first run: the resume keyed on params, data and code holds."""

import pickle

import pytest

from cpdyn import config
from cpdyn.ablation.grid import plan
from cpdyn.ablation.outputs import write_predictions
from cpdyn.ablation.train import train_cells
from cpdyn.checkpoints import load_checkpoint
from cpdyn.frames import garment_numbers
from tests.conftest import REPO
from tests.test_data_sets import segmented_data_set


def segmented_videos(tmp_path, frames=6, side=32):
    """Three pants and three towels, one drop each, as step 2 writes them (``segmented_data_set``)."""
    return segmented_data_set(tmp_path, {"pant": [1, 2, 3], "towel": [1, 2, 3]}, frames=frames, side=side)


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
        grid, extractor, _, _, _ = train_cells(
            cfg,
            plan(cfg, garment_numbers(videos_csv)),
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
