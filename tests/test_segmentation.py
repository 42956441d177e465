"""Segmentation against ground truth, crops, and the release pass-through."""

import numpy as np
import pytest

from cpdyn.config import SegmentConfig
from cpdyn.errors import CpdynError
from cpdyn.segmentation.masks import crop_square, mask_iou, segment_frame, square_box
from cpdyn.segmentation.run import segment_manifest
from tests.conftest import REPO, make_release
from tests.importing import run_import

SAMPLE = REPO / "data" / "captures"


def test_mask_iou():
    a = np.zeros((4, 4), bool)
    b = a.copy()
    a[:2] = True
    b[1:3] = True
    assert mask_iou(a, b) == pytest.approx(4 / 12)
    assert mask_iou(a, a) == 1.0


def test_green_background_and_sleeve_are_removed():
    bgr = np.zeros((60, 80, 3), np.uint8)
    bgr[:] = (56, 140, 41)  # green floor
    bgr[10:50, 5:12] = (60, 160, 30)  # green sleeve
    bgr[20:40, 30:60] = (200, 200, 200)  # a white garment
    bgr[25:35, 40:50] = (20, 22, 20)  # a dark fold inside it
    bgr[2, 2] = (0, 0, 255)  # a speck of noise
    mask = segment_frame(bgr, SegmentConfig())
    truth = np.zeros((60, 80), bool)
    truth[20:40, 30:60] = True
    assert mask_iou(mask, truth) > 0.97
    assert not mask[2, 2] and not mask[30, 8]


def test_square_crop_keeps_the_whole_garment_and_pads_outside():
    mask = np.zeros((60, 80), bool)
    mask[0:20, 70:80] = True
    box = square_box(mask, 0.1)
    crop = crop_square(mask.astype(np.uint8), box)
    assert crop.shape[0] == crop.shape[1] == box[2]
    assert crop.sum() == mask.sum()  # nothing lost, although the box runs past the frame


def test_segment_manifest_writes_per_video_arrays(raw_capture, tmp_path):
    res = run_import(raw_capture, tmp_path / "imp", progress=False)
    frames = segment_manifest(
        res.manifest, tmp_path / "seg", SegmentConfig(input_px=32, min_component_frac=0.01), workers=1, progress=False
    )
    with np.load(tmp_path / "seg" / "towel_1_move1.npz") as z:
        assert z["depth"].shape == (5, 32, 32) and z["depth"].dtype == np.uint16
        assert z["rgb"].shape == (5, 32, 32, 3)
        assert list(z["frame"]) == [1, 2, 3, 4, 5]
        assert (z["depth"][z["mask"] == 0] == 0).all()  # depth is masked
    assert frames.iou.min() > 0.95
    assert (tmp_path / "seg" / "segments.csv").exists()


def test_release_frames_pass_through(tmp_path):
    root = make_release(tmp_path / "r", depth_bits=16)
    res = run_import(root, tmp_path / "imp", progress=False)
    frames = segment_manifest(res.manifest, tmp_path / "seg", SegmentConfig(input_px=48), workers=1, progress=False)
    assert frames.iou.isna().all() and (frames.garment_pixels > 0).all()
    with np.load(tmp_path / "seg" / "pant_1_move1.npz") as z:
        assert z["depth"].max() > 0 and z["depth"].shape == (4, 48, 48)


def test_empty_masks_are_an_error(raw_capture, tmp_path):
    res = run_import(raw_capture, tmp_path / "imp", progress=False)
    everything_is_green = SegmentConfig(hue_min=0, hue_max=179, sat_min=0, val_min=0)
    with pytest.raises(CpdynError, match="empty garment mask"):
        segment_manifest(res.manifest, tmp_path / "seg", everything_is_green, workers=1, progress=False)


@pytest.mark.slow
def test_bundled_sample_meets_the_iou_target(tmp_path):
    """On the bundled synthetic sample, HSV masks reach mean IoU >= 0.95 against the simulator's masks."""
    assert SAMPLE.exists(), f"{SAMPLE} is missing: run 'make setup' (it runs 'dvc pull')"
    res = run_import(SAMPLE, tmp_path / "imp", progress=False)
    assert res.summary["videos"] == 200 and res.summary["garments"] == 20  # 10 drops per garment
    frames = segment_manifest(res.manifest, tmp_path / "seg", SegmentConfig(), progress=False)
    assert frames.iou.mean() >= 0.95
    assert len(frames) == res.summary["frames"]
