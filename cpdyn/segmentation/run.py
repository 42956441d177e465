"""Step 2's stage: every video of step 1's manifest segmented (``masks.segment_video``) into one
``{video_id}.npz`` (``cpdyn.segmented``), in worker processes, with its per-frame table and metrics."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from tqdm.auto import tqdm

from cpdyn import stage_files as files
from cpdyn.atomic import atomic_dir, atomic_path, write_csv
from cpdyn.config import SegmentConfig
from cpdyn.errors import CpdynError
from cpdyn.segmentation.masks import segment_video
from cpdyn.workers import process_pool


def _segment_one(job) -> tuple[str, pd.DataFrame]:
    video_id, rows, p, layout, out_dir = job
    seg = segment_video(rows, p, layout)
    with atomic_path(files.segmented_video(out_dir, video_id), ".npz") as tmp:
        np.savez(tmp, **seg)
    table = pd.DataFrame(
        {
            "video_id": video_id,
            "frame": seg["frame"],
            "iou": seg["iou"],
            "garment_pixels": seg["garment_pixels"],
            "box_y0": seg["box"][:, 0],
            "box_x0": seg["box"][:, 1],
            "box_side": seg["box"][:, 2],
        }
    )
    return video_id, table


def segment_manifest(
    manifest: pd.DataFrame,
    out_dir: str | os.PathLike,
    p: SegmentConfig,
    workers: int | None = None,
    progress: bool = True,
) -> pd.DataFrame:
    """Segment every video of the manifest into ``out_dir/{video_id}.npz`` and ``out_dir/segments.csv``;
    returns the per-frame table. The folder is written as a whole (a temporary sibling renamed into place):
    a killed run leaves the previous complete output, or none."""
    with atomic_dir(out_dir) as tmp:
        return _segment_into(manifest, tmp, p, workers, progress)


def _segment_into(manifest: pd.DataFrame, out: Path, p: SegmentConfig, workers: int | None, progress: bool):
    layout = str(manifest["layout"].iloc[0])
    jobs = [
        (vid, rows.sort_values("frame"), p, layout, str(out)) for vid, rows in manifest.groupby("video_id", sort=False)
    ]
    workers = min(workers or os.cpu_count() or 1, len(jobs))
    tables = []
    bar = tqdm(total=len(jobs), desc="segment", unit="video", disable=not progress)
    if workers <= 1:
        for job in jobs:
            tables.append(_segment_one(job)[1])
            bar.update()
    else:
        with process_pool(workers) as pool:
            for _, table in pool.map(_segment_one, jobs):
                tables.append(table)
                bar.update()
    bar.close()
    frames = pd.concat(tables, ignore_index=True)
    empty = frames[frames.garment_pixels == 0]
    if len(empty):
        first = empty.iloc[0]
        raise CpdynError(
            f"{len(empty)} frame(s) have an empty garment mask, e.g. {first.video_id} frame {first.frame}; "
            "check the segment.hue_*/sat_min/val_min thresholds in params.yaml (a green garment cannot be segmented "
            "from a green background)"
        )
    write_csv(out / files.SEGMENTS, frames)
    return frames


def write_metrics(frames: pd.DataFrame, input_px: int, path: str | os.PathLike) -> dict:
    """The stage's metrics to ``path``: frames, videos, input side and, where there is ground truth, the
    mask IoU (mean, median, worst frame)."""
    from cpdyn.atomic import write_json

    metrics = {"frames": int(len(frames)), "videos": int(frames["video_id"].nunique()), "input_px": int(input_px)}
    if frames["iou"].notna().any():
        metrics.update(
            iou_mean=round(float(frames["iou"].mean()), 4),
            iou_median=round(float(frames["iou"].median()), 4),
            iou_min=round(float(frames["iou"].min()), 4),
        )
    write_json(path, metrics)
    return metrics


@dataclass
class SegmentOutputs:
    """What the stage read and wrote, for the notebook to display."""

    manifest: pd.DataFrame  # step 1's frames
    frames: pd.DataFrame  # one row per segmented frame (segments.csv)
    metrics: dict  # the stage's metrics file


@dataclass(frozen=True, kw_only=True)
class SegmentPaths:
    """The stage's folders and files (``dvc.yaml`` names them; the notebook's parameters carry them)."""

    manifest_path: str | os.PathLike  # step 1's frame table
    out_dir: str | os.PathLike  # one {video_id}.npz per drop and segments.csv
    metrics_path: str | os.PathLike  # mask IoU and counts (dvc metrics show)


def run_stage(cfg: SegmentConfig, paths: SegmentPaths, *, progress=True, workers: int | None = None) -> SegmentOutputs:
    """Step 2: every frame of step 1's manifest (checked: a cut file names its stage) masked, cropped and
    resized into ``paths.out_dir``, and the stage's metrics written."""
    from cpdyn.tables import MANIFEST_COLUMNS, read_stage_table

    manifest = read_stage_table(paths.manifest_path, "import", MANIFEST_COLUMNS)
    frames = segment_manifest(manifest, paths.out_dir, cfg, workers=workers, progress=progress)
    return SegmentOutputs(manifest, frames, write_metrics(frames, cfg.input_px, paths.metrics_path))
