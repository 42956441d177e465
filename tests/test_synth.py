import json
from dataclasses import replace

import cv2
import numpy as np
import pandas as pd
import pytest

from cpdyn.synth.camera import XtionCamera
from cpdyn.synth.generate import SynthConfig, generate
from cpdyn.synth.simulate import DropConfig
from tests.conftest import tree_digest

TINY = dict(
    shapes=("towel", "tshirt"),
    garments_per_shape=1,
    drops=1,
    frames=6,
    fps=10.0,
    width=80,
    height=60,
    drop=DropConfig(mesh_spacing_m=0.08, settle_s=0.1),
)


def test_generator_is_deterministic_and_seed_dependent(tmp_path):
    a = generate(SynthConfig(seed=3, **TINY), tmp_path / "a", workers=2, progress=False)
    b = generate(SynthConfig(seed=3, **TINY), tmp_path / "b", workers=1, progress=False)
    c = generate(SynthConfig(seed=4, **TINY), tmp_path / "c", workers=1, progress=False)
    strip = lambda d: {k: v.split(":")[0] for k, v in tree_digest(d).items() if k != "session.json"}
    assert strip(a) == strip(b)  # same seed: identical bytes, whatever the number of workers
    assert strip(a) != strip(c)
    assert len([k for k in strip(a) if k.endswith(".png") and "/depth/" in k]) == 2 * 6


def test_generated_drop_has_ground_truth_and_physics(tmp_path):
    out = generate(SynthConfig(seed=0, **TINY), tmp_path / "s", workers=1, progress=False)
    meta = pd.read_csv(out / "towel_1" / "move1" / "frames.csv")
    assert list(meta.columns) == ["frame", "timestamp_s", "phase", "grasped", "centroid_height_m"]
    assert meta["grasped"].any()
    assert meta["centroid_height_m"].max() > meta["centroid_height_m"].iloc[0] + 0.02  # it was lifted
    depth = cv2.imread(str(out / "towel_1" / "move1" / "depth" / "003.png"), cv2.IMREAD_UNCHANGED)
    mask = cv2.imread(str(out / "towel_1" / "move1" / "mask" / "003.png"), cv2.IMREAD_GRAYSCALE)
    assert depth.dtype == np.uint16 and depth.shape == (60, 80)
    assert (mask > 0).sum() > 20
    assert 500 < np.median(depth[depth > 0]) < 3500
    session = json.loads((out / "session.json").read_text())
    assert session["width"] == 80 and session["fps"] == 10.0


def test_xtion_depth_quantisation_grows_with_distance():
    cam = XtionCamera(disparity_noise_px=0.0, edge_dropout=0.0)
    rng = np.random.default_rng(0)
    z = np.linspace(0.8, 3.0, 4000, dtype=np.float32)[None, :]
    mm = cam.sense_depth(z, rng)[0].astype(float)
    step = lambda lo, hi: np.diff(np.unique(mm[(z[0] > lo) & (z[0] < hi)])).mean()
    assert step(0.9, 1.1) < 5 < 9 < step(1.9, 2.1)  # ~3 mm at 1 m, ~11 mm at 2 m
    assert (cam.sense_depth(np.full((2, 2), 5.0, np.float32), rng) == 0).all()  # out of range: no reading


# the camera docstring's figures: (distance m, depth step mm, depth noise mm)
XTION_PRECISION = [(1.0, 2.9, 1.2), (1.5, 6.6, 2.6), (2.0, 11.7, 4.7)]


@pytest.mark.parametrize("size", [(640, 480), (320, 240), (160, 120)])
def test_xtion_depth_step_and_noise_are_the_native_sensors_at_every_output_size(size):
    base = XtionCamera(edge_dropout=0.0)
    cam = base.scaled(*size)
    assert cam.fx == pytest.approx(570.0 * size[0] / 640) and cam.sensor_fx == 570.0
    quantised = replace(cam, disparity_noise_px=0.0)
    noisy = replace(cam, disparity_step_px=1e-6)
    rng = np.random.default_rng(0)
    for z_m, step_mm, noise_mm in XTION_PRECISION:
        band = np.linspace(z_m - 0.05, z_m + 0.05, 20000, dtype=np.float32)[None, :]
        levels = np.unique(quantised.sense_depth(band, rng)[0].astype(float))
        assert np.diff(levels).mean() == pytest.approx(step_mm, rel=0.06)
        readings = noisy.sense_depth(np.full((200, 200), z_m, np.float32), rng).astype(float)
        # the readings are whole millimetres: rounding adds a variance of 1/12 mm^2
        assert np.sqrt(readings.var() - 1 / 12) == pytest.approx(noise_mm, rel=0.06)


def test_xtion_drops_pixels_at_depth_edges():
    cam = XtionCamera(edge_dropout=1.0)
    z = np.full((20, 40), 2.0, np.float32)
    z[:, 20:] = 1.0
    mm = cam.sense_depth(z, np.random.default_rng(0))
    assert (mm[:, 18:22] == 0).any() and (mm[:, :10] > 0).all()
