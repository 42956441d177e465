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
from cpdyn.errors import CpdynError
from cpdyn.labels import TASK_CLASSES, TASK_COLUMN
from cpdyn.segmented import StoredFrames, stored_segmented
from cpdyn.splits import leave_one_garment_out, shape_garment_numbers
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
    for t, median in enumerate(frame_medians(d)):
        on = d[t] > 0
        if on.any():
            out[t][on] = np.clip(0.5 + (median - d[t][on]) / (GARMENT_DEPTH_RANGE * full_scale), 0.02, 1.0)
    return out


def drop_number(video_id: str) -> int:
    """``pant_2_move10`` -> 10: drops in their recorded order (not the string order move1, move10, move2)."""
    tail = str(video_id).rsplit("_move", 1)[-1]
    return int(tail) if tail.isdigit() else 0


def depth_full_scale(depth_bits: int) -> float:
    """What depth 1.0 is: 4 m for 16-bit depth (mm), 255 for 8-bit release files."""
    return DEPTH_FULL_SCALE_MM if depth_bits == 16 else 255.0


_MEDIANS: dict[tuple, np.ndarray] = {}  # (file, its size, mtime and inode) -> frame_medians of its depth
_MEDIANS_KEPT = 4096  # videos; 4 bytes a frame


def file_medians(path: Path, depth: np.ndarray | StoredFrames) -> np.ndarray:
    """``frame_medians`` of a segmented file's depth, computed once per file (and version of it) in a process:
    every run of a stage reads a video's depth medians from here, not from its pages."""
    st = path.stat()
    key = (str(path.resolve()), st.st_size, st.st_mtime_ns, st.st_ino)
    if key not in _MEDIANS:
        if len(_MEDIANS) >= _MEDIANS_KEPT:
            _MEDIANS.pop(next(iter(_MEDIANS)))
        _MEDIANS[key] = frame_medians(depth)
    return _MEDIANS[key]


def frame_medians(depth: np.ndarray | StoredFrames) -> np.ndarray:
    """Each frame's median garment depth (over its non-zero pixels; 0 for a frame without one), float32 as
    ``garment_relative_depth`` computes it."""
    if isinstance(depth, StoredFrames):
        depth = depth.array()
    out = np.zeros(len(depth), np.float32)
    for t in range(len(depth)):
        d = np.asarray(depth[t], np.float32)
        on = d > 0
        if on.any():
            out[t] = np.median(d[on])
    return out


def video_input(seg: dict[str, np.ndarray], modality: str, depth_bits: int, depth_input: str) -> torch.Tensor:
    """``[T, C, S, S]`` float32 in [0, 1] for one segmented video. Depth is scaled by its full scale
    (``paper``, as the original code) or made relative to the garment (``garment``)."""
    return video_frames(seg, modality, depth_bits, depth_input).decode("cpu").contiguous()


def video_frames(
    seg: dict[str, np.ndarray | StoredFrames],
    modality: str,
    depth_bits: int,
    depth_input: str,
    medians=frame_medians,
) -> Frames:
    """One segmented video's frames for ``modality``, held as step 2 stored them (``Frames``): arrays, or the
    file's frames (``StoredFrames``, read per batch). ``medians``: what gives the garment's median depth of each
    frame from the video's depth (``frame_medians``, or a cache of it), called only for garment-relative depth."""
    if modality not in ("depth", "rgb"):
        raise CpdynError(f"modality {modality!r} is not depth or rgb (params.yaml)")
    if modality == "depth" and depth_input not in DEPTH_INPUTS:
        raise CpdynError(f"depth input {depth_input!r} is not garment or paper (params.yaml ablation.depth_input)")
    stored = seg[modality]
    n = len(stored)
    scale = depth_full_scale(depth_bits) if modality == "depth" else 255.0
    garment = modality == "depth" and depth_input == "garment"
    median = medians(seg["depth"]) if garment else np.zeros(n, np.float32)
    return Frames(
        (stored if isinstance(stored, StoredFrames) else StoredFrames.holding(stored),),
        np.zeros(n, np.int32),
        np.arange(n),
        torch.from_numpy(median),
        torch.full((n,), scale, dtype=torch.float32),
        modality,
        depth_input if modality == "depth" else "paper",
    )


@dataclass(frozen=True, eq=False)
class Frames:
    """Frames as step 2 stored them, the model's float input made per batch (``decode``).

    ``sources`` are the videos' uint8 RGB ``[T, S, S, 3]`` or integer depth ``[T, S, S]`` (mm at 16 bits: 2 bytes
    a pixel), a quarter (RGB) or half (depth) of the float32 input: step 2's files (``StoredFrames``, whose frames
    are read when a batch is decoded) or arrays. Frame ``i`` is frame ``frame[i]`` of ``sources[source[i]]``:
    picking frames (``frames[key]``) and joining videos (``Frames.cat``) copy no pixel. Per frame, ``median`` is
    the garment's median depth (garment-relative depth) and ``scale`` what 1.0 is. ``decode`` gives exactly the
    floats ``garment_relative_depth`` and the full-scale division give (IEEE division and clipping in float32
    either way), ``[N, C, S, S]``, channels-last for RGB."""

    sources: tuple[StoredFrames, ...]
    source: np.ndarray  # [N] int32: which source each frame is in
    frame: np.ndarray  # [N] int64: its row there
    median: torch.Tensor  # [N] float32
    scale: torch.Tensor  # [N] float32
    modality: str
    depth_input: str

    def __len__(self) -> int:
        return len(self.median)

    @property
    def shape(self) -> tuple[int, ...]:
        """The decoded shape ``[N, C, S, S]``."""
        side = self.sources[0].shape[1] if self.sources else 0
        return (len(self), 3 if self.modality == "rgb" else 1, side, side)

    @property
    def nbytes_per_frame(self) -> int:
        """The bytes one frame holds as stored (1 a pixel and channel for RGB, 2 a pixel for 16-bit depth), not
        the 4 a pixel and channel of its float32 input."""
        return self.sources[0].frame_bytes if self.sources else 0

    def __getitem__(self, key) -> Frames:
        """The frames ``key`` picks (a slice, or indices): their places, no pixel read."""
        if not isinstance(key, slice):
            key = np.asarray(key.numpy() if isinstance(key, torch.Tensor) else key, np.int64)
        per_frame = key if isinstance(key, slice) else torch.from_numpy(key)
        return Frames(
            self.sources,
            self.source[key],
            self.frame[key],
            self.median[per_frame],
            self.scale[per_frame],
            self.modality,
            self.depth_input,
        )

    def pixels(self) -> np.ndarray:
        """The stored frames in order ``[N, S, S(, 3)]``, read from their sources (one ``pread`` a frame from a
        file)."""
        dtype = np.result_type(*{s.dtype for s in self.sources}) if self.sources else np.uint8
        out = np.empty((len(self), *(self.sources[0].shape[1:] if self.sources else ())), dtype)
        sources = self.sources
        for row, (source, frame) in enumerate(zip(self.source.tolist(), self.frame.tolist())):
            sources[source].read_frame(frame, out[row : row + 1])
        return out

    def decode(self, device) -> torch.Tensor:
        """The float32 model input on ``device``: the compact frames are read, moved, then scaled there."""
        x = torch.from_numpy(self.pixels()).to(device)
        if self.modality == "rgb":
            return x.permute(0, 3, 1, 2).float() / 255.0
        d = x.float()
        scale = self.scale.to(device)[:, None, None]
        if self.depth_input == "paper":
            return torch.clamp(d / scale, 0.0, 1.0)[:, None]
        span = (scale.double() * GARMENT_DEPTH_RANGE).float()  # as numpy: the float64 product, then float32
        rel = torch.clamp(0.5 + (self.median.to(device)[:, None, None] - d) / span, 0.02, 1.0)
        return torch.where(d > 0, rel, torch.zeros((), device=rel.device))[:, None]

    @staticmethod
    def cat(parts: list[Frames]) -> Frames:
        """The frames of ``parts`` in order, no pixel copied."""
        if not parts:
            return Frames(
                (), np.zeros(0, np.int32), np.zeros(0, np.int64), torch.empty(0), torch.empty(0), "rgb", "paper"
            )
        offsets = np.cumsum([0] + [len(p.sources) for p in parts])
        return Frames(
            tuple(s for p in parts for s in p.sources),
            np.concatenate([p.source + o for p, o in zip(parts, offsets)]).astype(np.int32),
            np.concatenate([p.frame for p in parts]),
            torch.cat([p.median for p in parts]),
            torch.cat([p.scale for p in parts]),
            parts[0].modality,
            parts[0].depth_input,
        )


def model_input(x: Frames | torch.Tensor, device) -> torch.Tensor:
    """``x`` as the network's float input on ``device``: ``Frames`` decoded, a tensor (a frame already scaled,
    as the streaming predictor makes) moved."""
    return x.decode(device) if isinstance(x, Frames) else x.to(device)


@dataclass
class VideoSet:
    """The videos of one split with their labels; ``inputs[video_id]`` is its ``Frames`` (``[T, C, S, S]``
    decoded)."""

    videos: pd.DataFrame  # video_id, garment, shape, weight_class, split, ...
    inputs: dict[str, Frames]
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

    def frames(self, tasks=None) -> tuple[Frames, dict[str, torch.Tensor], np.ndarray]:
        """All frames in one ``Frames`` (nothing copied): (x [N, C, S, S] decoded, labels per task of ``tasks``
        (default: all) [N], video_id per frame)."""
        ids = self.videos["video_id"].tolist()
        counts = [len(self.inputs[v]) for v in ids]
        x = Frames.cat([self.inputs[v] for v in ids])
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


def garment_numbers(videos_csv: str | os.PathLike) -> dict[str, set[int]]:
    """Per shape, the garment numbers of step 1's videos (what ``ablation.folds`` is checked against)."""
    return shape_garment_numbers(read_stage_table(videos_csv, "import", SPLIT_INPUT_COLUMNS))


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
    """Every imported video with its split and its model input for ``modality`` (``Frames``: step 2's files,
    their frames read and decoded per batch).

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
        inputs[row.video_id] = video_frames(
            stored_segmented(path),
            modality,
            int(getattr(row, "depth_bits", 16)),
            depth_input,
            lambda depth, path=path: file_medians(path, depth),
        )
    return VideoSet(videos, inputs)
