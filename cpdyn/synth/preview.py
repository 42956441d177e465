"""One lifted frame per shape at full resolution: how the generator's garments hang.

Each shape's first garment of a catalogue is grasped at the middle of its top edge (waist or
collar), lifted by 62 cm and rendered at 640x480 during the hold,
so that its outline shows (the captures grasp at random points, which hides it more often).
"""

from __future__ import annotations

import numpy as np

from cpdyn import stage_files as files
from cpdyn.synth.camera import XtionCamera
from cpdyn.synth.garments import GarmentSpec
from cpdyn.synth.simulate import DropConfig, simulate_drop

PREVIEW_DROP = DropConfig(
    frames=14,
    fps=6.0,
    grasp="top",
    lift_height_m=(0.62, 0.62),
    lift_speed_m_s=(0.6, 0.6),
    hold_s=(1.0, 1.0),
    approach_s=(0.2, 0.2),
    fold_probability=0.0,
    settle_s=0.0,
)


def lifted_frames(
    garments: list[GarmentSpec], sim_seed: int = 0, width: int = 640, height: int = 480
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """``{garment_id: (RGB frame, garment mask)}`` of each shape's lowest-numbered garment, mid-hold."""
    first: dict[str, GarmentSpec] = {}
    for g in sorted(garments, key=lambda g: g.number):
        first.setdefault(g.shape, g)
    camera = XtionCamera().scaled(width, height)
    frames = {}
    for spec in first.values():
        rec = simulate_drop(spec, camera, PREVIEW_DROP, np.random.SeedSequence([sim_seed, 999]))
        hold = [i for i, p in enumerate(rec.phase) if p == "hold"]
        k = hold[len(hold) // 2] if hold else -1
        frames[spec.garment_id] = (rec.rgb[k], rec.mask[k])
    return frames


def session_garments(source) -> tuple[list[GarmentSpec] | None, str]:
    """The garments of a ``cpdyn synth`` session in ``source``, for its preview, or None and why there is none
    (not a synth session, or a catalogue.csv that is not synth's: a ``garment,grams`` catalogue labels weights
    but does not describe garments)."""
    from pathlib import Path

    from cpdyn.errors import CpdynError
    from cpdyn.synth.garments import read_catalogue

    source = Path(source)
    if not ((source / files.SESSION).is_file() and (source / files.CATALOGUE).is_file()):
        return None, "Not a `cpdyn synth` session: no simulated preview."
    try:
        return read_catalogue(source / files.CATALOGUE), ""
    except CpdynError as exc:
        return None, f"No simulated preview: the catalogue does not describe the garments for the simulator ({exc})."
