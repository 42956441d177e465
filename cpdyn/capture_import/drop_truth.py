"""How a garment falls after the gripper lets go, from the ground truth that ``cpdyn synth`` writes.

Each drop's ``frames.csv`` has the garment's centroid height per frame and the phase (``fall``
from the release on). The time from release to half the drop height is the figure that shows
whether weight changes the motion: in air a light garment falls slower than a heavy one of the
same shape.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pandas as pd

from cpdyn import stage_files as files
from cpdyn.capture_import.label_files import catalogue_weights
from cpdyn.labels import DROP_PHASES


def release_index(frames: pd.DataFrame) -> int | None:
    """Row of the last frame still held (the height at the release), or None when the drop holds no release."""
    fall = np.flatnonzero(frames["phase"].to_numpy() == "fall")
    return max(int(fall[0]) - 1, 0) if len(fall) else None


PHASES = DROP_PHASES  # the phases of a drop, in their order
SETTLED_FRAC = 0.1  # a falling garment counts as settled within this share of the drop height above its final height


def drop_phases(frames: pd.DataFrame, settled_frac: float = SETTLED_FRAC) -> np.ndarray:
    """Each frame's phase of the drop: the simulator's ``approach``, ``lift``, ``hold`` and ``fall``,
    with ``fall`` split in two. From the first frame after the release whose centroid is within
    ``settled_frac`` of the drop height above its final height, the garment is ``settled``: the
    pile it ends in."""
    phase = frames["phase"].astype(str).to_numpy(dtype=object).copy()
    r = release_index(frames)
    if r is None:
        return phase
    h = frames["centroid_height_m"].to_numpy(dtype=float)
    drop = h[r] - h[-1]
    if not drop > 0:
        return phase
    near = np.flatnonzero(h[r + 1 :] - h[-1] <= settled_frac * drop)
    if len(near):
        start = r + 1 + int(near[0])
        phase[start:] = np.where(phase[start:] == "fall", "settled", phase[start:])
    return phase


def half_drop_time(frames: pd.DataFrame, fraction: float = 0.5) -> float:
    """Seconds from the release to the first moment the centroid has fallen half (``fraction``) the drop height.

    The drop height is the centroid's height at the release minus its height at the last frame
    (the garment has settled). Linear interpolation between frames; NaN when the drop holds no release.
    """
    if (frames["phase"] == "fall").sum() < 2:
        return float("nan")
    t = frames["timestamp_s"].to_numpy(dtype=float)
    h = frames["centroid_height_m"].to_numpy(dtype=float)
    r = release_index(frames)
    half = h[r] - fraction * (h[r] - h[-1])
    below = np.flatnonzero(h[r:] <= half)
    if not len(below):
        return float("nan")
    k = r + below[0]
    if k == r:
        return 0.0
    frac = (h[k - 1] - half) / max(h[k - 1] - h[k], 1e-12)
    return float(t[k - 1] + frac * (t[k] - t[k - 1]) - t[r])


def drops(captures: str | os.PathLike) -> list[Path]:
    """Every drop folder of a raw capture session that has ground truth (``frames.csv``)."""
    return sorted(p.parent for p in Path(captures).glob("*/move*/frames.csv"))


def weights_of_videos(videos: pd.DataFrame) -> dict[str, tuple[str, float]]:
    """garment -> (weight class, grams) from the import's ``videos.csv`` table."""
    first = videos.drop_duplicates("garment")
    return {g: (w, float(m)) for g, w, m in zip(first["garment"], first["weight_class"], first["grams"], strict=True)}


def fall_table(captures: str | os.PathLike, weights: dict[str, tuple[str, float]] | None = None) -> pd.DataFrame:
    """One row per drop: garment, drop, weight class, grams and the time from release to half the drop height.
    ``weights``: garment -> (weight class, grams), e.g. ``weights_of_videos(import result.videos)``; default:
    the session's catalogue.csv."""
    captures = Path(captures)
    weight = catalogue_weights(captures / files.CATALOGUE) if weights is None else weights
    rows = []
    for d in drops(captures):
        garment = d.parent.name
        w, grams = weight.get(garment, ("unknown", float("nan")))
        rows.append(
            {
                "garment": garment,
                "drop": d.name,
                "video_id": f"{garment}_{d.name}",
                "weight_class": w,
                "grams": grams,
                "half_drop_s": half_drop_time(pd.read_csv(d / files.DROP_TRUTH)),
            }
        )
    return pd.DataFrame(rows, columns=["garment", "drop", "video_id", "weight_class", "grams", "half_drop_s"])


def fall_curves(captures: str | os.PathLike, weights: dict[str, tuple[str, float]] | None = None) -> pd.DataFrame:
    """Centroid height against time after the release, every frame of every drop (long format); ``weights`` as
    for ``fall_table``."""
    captures = Path(captures)
    weight = catalogue_weights(captures / files.CATALOGUE) if weights is None else weights
    parts = []
    for d in drops(captures):
        frames = pd.read_csv(d / files.DROP_TRUTH)
        r = release_index(frames)
        if r is None:
            continue
        after = frames.iloc[r:]
        parts.append(
            pd.DataFrame(
                {
                    "video_id": f"{d.parent.name}_{d.name}",
                    "weight_class": weight.get(d.parent.name, ("unknown",))[0],
                    "t_after_release_s": after["timestamp_s"].to_numpy() - frames["timestamp_s"].iloc[r],
                    "centroid_height_m": after["centroid_height_m"].to_numpy(),
                }
            )
        )
    return (
        pd.concat(parts, ignore_index=True)
        if parts
        else pd.DataFrame(columns=["video_id", "weight_class", "t_after_release_s", "centroid_height_m"])
    )
