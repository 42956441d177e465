"""Segmented videos as model inputs: per-video tensors, labels and the leave-one-garment-out split.

Shared by steps 3-5. A video's frames come from ``build/segment/{video_id}.npz`` (step 2);
depth (mm, 16-bit, or 0-255 for 8-bit release files) is scaled to [0, 1] by its full scale,
RGB by 255. Frames stay in their video's order so windows can be cut from them.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from cpdyn import stage_files as files
from cpdyn.errors import CpdynError, ParamError
from cpdyn.labels import TASK_CLASSES, TASK_COLUMN
from cpdyn.segmentation import load_segmented
from cpdyn.splits import leave_one_garment_out
from cpdyn.tables import SPLIT_COLUMNS, read_stage_table

SPLIT_INPUT_COLUMNS = ("video_id", "garment")  # what the leave-one-garment-out split reads of videos.csv

DEPTH_FULL_SCALE_MM = 4000.0  # Xtion range; 16-bit depth is in mm
DEPTH_INPUTS = ("garment", "paper")
GARMENT_DEPTH_RANGE = 0.15  # garment-relative depth: +-7.5 % of full scale (+-300 mm at 16 bits) around the median


def garment_relative_depth(depth: np.ndarray, full_scale: float) -> np.ndarray:
    """Masked depth ``[T, S, S]`` (0 = background) relative to each frame's garment: 0.5 at the median
    garment depth, nearer is larger, ``GARMENT_DEPTH_RANGE`` of full scale spans 0..1; background stays 0.

    The garment's distance from the camera says where it was dropped, not what it is; its relief says
    what it is. Frames with no garment pixel stay all zero."""
    d = depth.astype(np.float32)
    out = np.zeros_like(d)
    for t in range(len(d)):
        on = d[t] > 0
        if on.any():
            median = np.median(d[t][on])
            out[t][on] = np.clip(0.5 + (median - d[t][on]) / (GARMENT_DEPTH_RANGE * full_scale), 0.02, 1.0)
    return out


def drop_number(video_id: str) -> int:
    """``pant_2_move10`` -> 10: drops in their recorded order (not the string order move1, move10, move2)."""
    tail = str(video_id).rsplit("_move", 1)[-1]
    return int(tail) if tail.isdigit() else 0


def parse_list(value, allowed: tuple[str, ...], name: str) -> list[str]:
    """``"alexnet,vgg16"`` (or a list) -> checked list; a clear error names the param."""
    import difflib

    items = [v.strip() for v in (value.split(",") if isinstance(value, str) else value) if str(v).strip()]
    bad = [v for v in items if v not in allowed]
    if bad or not items:
        near = difflib.get_close_matches(bad[0], allowed, n=1) if bad else []
        raise ParamError(
            f"params.yaml {name}: {', '.join(bad) or 'nothing'} not allowed"
            + (f" (did you mean {near[0]}?)" if near else "")
            + f"; choose from {', '.join(allowed)} (comma-separated)"
        )
    return items


def video_input(seg: dict[str, np.ndarray], modality: str, depth_bits: int, depth_input: str) -> torch.Tensor:
    """``[T, C, S, S]`` float32 in [0, 1] for one segmented video. Depth is scaled by its full scale
    (``paper``, as the original code) or made relative to the garment (``garment``)."""
    if modality == "depth":
        scale = DEPTH_FULL_SCALE_MM if depth_bits == 16 else 255.0
        if depth_input == "garment":
            x = garment_relative_depth(seg["depth"], scale)[:, None]
        elif depth_input == "paper":
            x = np.clip(seg["depth"].astype(np.float32) / scale, 0.0, 1.0)[:, None]
        else:
            raise CpdynError(f"depth input {depth_input!r} is not garment or paper (params.yaml ablation.depth_input)")
    elif modality == "rgb":
        x = seg["rgb"].astype(np.float32).transpose(0, 3, 1, 2) / 255.0
    else:
        raise CpdynError(f"modality {modality!r} is not depth or rgb (params.yaml)")
    return torch.from_numpy(np.ascontiguousarray(x))


@dataclass
class VideoSet:
    """The videos of one split with their labels; ``inputs[video_id]`` is ``[T, C, S, S]``."""

    videos: pd.DataFrame  # video_id, garment, shape, weight_class, split, ...
    inputs: dict[str, torch.Tensor]
    stride: dict[str, int] = field(default_factory=dict)  # every k-th frame of the video kept (absent: 1)

    def frame_index(self, video_id: str) -> np.ndarray:
        """The index in its video of each frame of ``inputs[video_id]``."""
        return np.arange(len(self.inputs[video_id])) * self.stride.get(video_id, 1)

    def labels(self, task: str) -> np.ndarray:
        """Each video's class index for ``task``; a video without a label of the task (an ``unknown`` weight)
        is a ``CpdynError`` naming its garments."""
        classes = TASK_CLASSES[task]
        column = self.videos[TASK_COLUMN[task]]
        unlabelled = sorted(set(self.videos.loc[~column.isin(classes), "garment"]))
        if unlabelled:
            raise CpdynError(
                f"{len(unlabelled)} garment(s) have no {task} label ({TASK_COLUMN[task]} "
                f"{sorted(set(column[~column.isin(classes)].astype(str)))}), e.g. {', '.join(unlabelled[:5])}: give "
                "them a weight in the catalogue (import.catalogue, or the source's catalogue.csv) and rerun the "
                f"import, or leave {task} out of ablation.tasks"
            )
        return column.map(classes.index).to_numpy(np.int64)

    def frames(self, tasks=None) -> tuple[torch.Tensor, dict[str, torch.Tensor], np.ndarray]:
        """All frames stacked: (x [N, C, S, S], labels per task of ``tasks`` (default: all) [N], video_id per
        frame)."""
        ids = self.videos["video_id"].tolist()
        counts = [len(self.inputs[v]) for v in ids]
        x = torch.cat([self.inputs[v] for v in ids]) if ids else torch.empty(0)
        labels = {t: torch.from_numpy(np.repeat(self.labels(t), counts)) for t in tasks or TASK_CLASSES}
        return x, labels, np.repeat(np.array(ids, dtype=object), counts)

    def subset(self, split: str) -> VideoSet:
        v = self.videos[self.videos["split"] == split].reset_index(drop=True)
        keep = list(v["video_id"])
        return VideoSet(v, {k: self.inputs[k] for k in keep}, {k: self.stride[k] for k in keep if k in self.stride})


def video_split(
    videos_csv: str | os.PathLike,
    fold: int | None = None,
    val_garments: int | None = None,
    split_csv: str | os.PathLike | None = None,
) -> pd.DataFrame:
    """The imported videos (sorted by video_id) with their ``split``: train, val or test of the
    leave-one-garment-out ``fold`` with ``val_garments`` held-out garments of each shape for validation, or
    the one step 3 saved in ``split_csv`` (video_id, split)."""
    videos = read_stage_table(videos_csv, "import", SPLIT_INPUT_COLUMNS)
    videos = videos.sort_values("video_id", kind="stable").reset_index(drop=True)
    if split_csv is not None:
        saved = read_stage_table(split_csv, "ablation", SPLIT_COLUMNS).set_index("video_id")["split"]
        missing = sorted(set(videos["video_id"]) - set(saved.index))
        if missing:
            raise CpdynError(
                f"{split_csv} has no split for {len(missing)} videos (e.g. {missing[0]}): rerun the ablation stage "
                "(dvc repro ablation)"
            )
        videos["split"] = videos["video_id"].map(saved).to_numpy()
    else:
        if None in (fold, val_garments):
            raise TypeError("video_split needs split_csv, or fold and val_garments")
        videos["split"] = leave_one_garment_out(videos, fold=fold, val_garments=val_garments).to_numpy()
    return videos


def load_videos(
    videos_csv: str | os.PathLike,
    segment_dir: str | os.PathLike,
    modality: str,
    *,
    depth_input: str,
    split_csv: str | os.PathLike | None = None,
    fold: int | None = None,
    val_garments: int | None = None,
) -> VideoSet:
    """Every imported video with its split and its model input for ``modality``.

    The split is the one saved by step 3 in ``split_csv`` (video_id, split), so that steps 4 and 5 use
    exactly the videos step 3 held out, or else the leave-one-garment-out ``fold`` with ``val_garments``
    whole garments of each shape for validation (``ablation:``'s values: there are no defaults)."""
    if split_csv is None and None in (fold, val_garments):
        raise TypeError("load_videos needs split_csv, or fold and val_garments")
    videos = video_split(videos_csv, fold, val_garments, split_csv)
    segment_dir = Path(segment_dir)
    inputs = {}
    for row in videos.itertuples():
        path = files.segmented_video(segment_dir, row.video_id)
        if not path.is_file():
            raise CpdynError(
                f"{path} is missing for video {row.video_id}: run the segment stage first (dvc repro segment)"
            )
        inputs[row.video_id] = video_input(
            load_segmented(path), modality, int(getattr(row, "depth_bits", 16)), depth_input
        )
    return VideoSet(videos, inputs)
