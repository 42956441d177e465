"""Step 1's run: scan, label, check, decide what is left out, and write the manifest.

``run_stage(cfg, paths)`` is the stage's entry point: ``cfg`` is the ``import:`` section of ``params.yaml``
(``cpdyn.config.ImportConfig``, checked there), ``paths`` the folder it writes and its metrics file;
``import_captures(cfg, out)`` is the import itself (what ``cpdyn import`` runs).
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from cpdyn import stage_files as files
from cpdyn.atomic import atomic_dir, write_csv, write_json
from cpdyn.capture_import import checks
from cpdyn.capture_import.images import inspect_all
from cpdyn.capture_import.label_files import read_catalogue, read_release_csvs
from cpdyn.capture_import.layouts import (
    RELEASE_FPS,
    RELEASE_RESOLUTION,
    check_videos_present,
    detect_layout,
    scan_raw,
    scan_release,
)
from cpdyn.capture_import.problems import CaptureImportError, Problem
from cpdyn.config import ImportConfig
from cpdyn.errors import check_path_text
from cpdyn.labels import SHAPES, WEIGHT_CLASSES, garment_id


@dataclass
class ImportResult:
    layout: str
    manifest: pd.DataFrame
    videos: pd.DataFrame
    problems: list[Problem]
    summary: dict = field(default_factory=dict)

    def write_metrics(self, path: str | os.PathLike) -> dict:
        """The stage's metrics (layout, frames, videos, garments, skipped) to ``path``, atomically."""
        metrics = {k: self.summary[k] for k in ("layout", "frames", "videos", "garments", "skipped_count")}
        write_json(path, metrics)
        return metrics

    def describe(self) -> str:
        s = self.summary
        text = f"imported {s['frames']} frames in {s['videos']} videos ({self.layout} layout) -> {s['out']}"
        if self.problems:
            text += f"; skipped {len(self.problems)} problem(s), listed in {s['out']}/{files.IMPORT_SUMMARY}"
        return text


@dataclass
class Scan:
    """What the scan of a source found: one row per frame file, the labels per garment, the problems."""

    layout: str
    rows: list[dict]
    problems: list[Problem]
    labels: dict[str, dict]
    label_source: str
    expected_hw: tuple[int, int]
    fps: float


@dataclass(frozen=True, kw_only=True)
class ImportPaths:
    """The stage's folders and files (``dvc.yaml`` names them; the notebook's parameters carry them)."""

    out_dir: str | os.PathLike  # manifest.csv, videos.csv, import_summary.json
    metrics_path: str | os.PathLike  # the counts (dvc metrics show)


def run_stage(cfg: ImportConfig, paths: ImportPaths, *, progress=True) -> ImportResult:
    """Step 1: ``import_captures`` into ``paths.out_dir`` and the stage's metrics (its counts)."""
    result = import_captures(cfg, paths.out_dir, progress=progress)
    result.write_metrics(paths.metrics_path)
    return result


def import_captures(
    cfg: ImportConfig,
    out: str | os.PathLike,
    *,
    workers: int | None = None,
    progress: bool = True,
    videos: set[str] | None = None,
) -> ImportResult:
    """Validate the captures in ``cfg.source`` and write manifest.csv, videos.csv and import_summary.json to
    ``out``. The source is only read. ``out`` is written as a whole: into a temporary sibling folder renamed
    into place at the end, so a killed import leaves the previous complete output (or none), never a mix.
    ``videos``: only these drops are checked and imported (a stream of one drop), each one the source must
    hold; the rest of the source is scanned for its file names and labels, and no image of it is read."""
    source, out = Path(cfg.source), Path(out)
    check_path_text(source, "source")
    check_path_text(out, "--out")
    layout = detect_layout(source)
    check_out(source, out)
    scan = scan_source(source, layout, cfg, videos)
    frames = pd.DataFrame(scan.rows)
    if videos is not None:
        frames, scan = only_videos(frames, scan, videos, source)
    images = inspect_all(
        frames.loc[frames.modality != "mask", "path"].tolist(),
        workers or os.cpu_count() or 1,
        progress,
        cfg.max_image_pixels,
    )
    problems = scan.problems + checks.check_frames(
        frames, images, scan.layout, scan.expected_hw, str(cfg.release_depth_bits)
    )
    problems += checks.check_numbering(frames, {(p.video_id, p.frame) for p in problems if p.scope == "frame"})
    bits_seen, mixed = checks.mixed_bit_depths(source, frames, images, problems)
    problems += mixed
    pairs = kept_frames(frames, problems)
    short = checks.short_videos(pairs, cfg.min_frames)
    problems += short
    pairs = pairs[~pairs.video_id.isin({p.video_id for p in short})]
    if cfg.on_error == "skip":
        problems += checks.left_out_with(frames, pairs, problems)
    refuse(problems, cfg.on_error, source, out, pairs.empty)
    manifest = build_manifest(pairs, frames, scan, images)
    videos = video_table(manifest)
    summary = import_summary(scan, cfg, source, out, manifest, videos, problems, bits_seen)
    with atomic_dir(out) as tmp:
        write_csv(tmp / files.MANIFEST, manifest)
        write_csv(tmp / files.VIDEOS, videos)
        write_json(tmp / files.IMPORT_SUMMARY, summary)
    return ImportResult(scan.layout, manifest, videos, problems, summary)


def only_videos(frames: pd.DataFrame, scan: Scan, videos: set[str], source: Path) -> tuple[pd.DataFrame, Scan]:
    """The scan's frame files and problems of ``videos`` alone; a video the source lacks is an error that names
    some it has."""
    check_videos_present(videos, set(frames["video_id"]) if len(frames) else set(), source)
    problems = [p for p in scan.problems if not p.video_id or p.video_id in videos]
    rows = [r for r in scan.rows if r["video_id"] in videos]
    return frames[frames["video_id"].isin(videos)].reset_index(drop=True), dataclasses.replace(
        scan, rows=rows, problems=problems
    )


def scan_source(source: Path, layout: str, cfg: ImportConfig, videos: set[str] | None) -> Scan:
    """Scan the frame files of ``layout`` and read the labels: the raw layout's catalogue (``cfg.catalogue``
    or the source's own ``catalogue.csv``), the release's split CSVs (or ``cfg.catalogue`` without them). With
    ``videos``, a raw source's other drops are not listed (a release is listed whole, then cut)."""
    thresholds = (cfg.light_max_g, cfg.heavy_min_g)
    catalogue = Path(cfg.catalogue) if cfg.catalogue else None
    labels: dict[str, dict] = {}
    if layout == "raw":
        rows, problems, session = scan_raw(source, videos)
        problems += checks.missing_drops(source, session, rows)
        expected_hw = (int(session.get("height", 480)), int(session.get("width", 640)))
        fps = float(session.get("fps", 30.0))
        cat_path = catalogue or source / files.CATALOGUE
        if catalogue and not cat_path.is_file():
            raise CaptureImportError(
                f"{cat_path}: garment catalogue not found (--catalogue / import.catalogue); give an existing CSV "
                "with columns garment,grams or garment,weight_class, "
                "or leave it empty to use the source's catalogue.csv"
            )
        if cat_path.exists():
            labels, cat_problems = read_catalogue(cat_path, thresholds)
            problems += cat_problems
        label_source = str(cat_path) if cat_path.exists() else "none"
        if videos is None:  # the whole source: nothing in it left out unsaid
            named = sorted(labels) or sorted({garment_id(r["shape"], r["number"]) for r in rows})
            problems += checks.unmatched_folders(source, named)
            problems += checks.garments_without_drops(source, labels, rows, problems)
    else:
        rows, problems, csvs = scan_release(source)
        expected_hw, fps = RELEASE_RESOLUTION, RELEASE_FPS
        labels, csv_problems = read_release_csvs(csvs)
        problems += csv_problems
        label_source = ", ".join(sorted({str(c) for c in csvs})) if labels else "file names"
        if not labels and catalogue:
            labels, cat_problems = read_catalogue(catalogue, thresholds)
            problems += cat_problems
            label_source = str(catalogue)
    if not rows:
        raise CaptureImportError(
            f"{source}: the capture folder holds no frames; add captures or generate them with 'cpdyn synth --out "
            f"{source}'"
        )
    if labels and label_source in (str(catalogue), str(source / files.CATALOGUE)):  # a catalogue lists every garment
        problems += checks.unlisted_garments(rows, labels, label_source)
    return Scan(layout, rows, problems, labels, label_source, expected_hw, fps)


def kept_frames(frames: pd.DataFrame, problems: list[Problem]) -> pd.DataFrame:
    """The (depth, RGB) pairs of frame files that no problem leaves out: not a refused frame, nor in a refused
    video or garment, nor after a gap in the frame numbers."""
    bad_frames = {(p.video_id, p.frame) for p in problems if p.scope == "frame"}
    gap_start = {p.video_id: p.frame for p in problems if p.scope == "gap"}
    bad_videos = {p.video_id for p in problems if p.scope == "video"}
    bad_garments = {p.video_id for p in problems if p.scope == "garment"}
    index = ["video_id", "shape", "number", "drop", "frame"]
    images = frames[frames.modality.isin(["depth", "rgb"])]
    pairs = (
        images.pivot_table(index=index, columns="modality", values="path", aggfunc="first").reset_index()
        if len(images)
        else pd.DataFrame(columns=index)
    )
    # a modality no drop has (its folder refused, say a link leaving the source) is a column of gaps, not a bug
    pairs = pairs.reindex(columns=[*index, "depth", "rgb"]).dropna(subset=["depth", "rgb"])
    pairs["garment"] = pairs["shape"] + "_" + pairs["number"].astype(str)
    keep = ~pairs.apply(
        lambda r: (r.video_id, r.frame) in bad_frames or r.video_id in bad_videos or r.garment in bad_garments, axis=1
    )
    keep &= ~pairs.apply(lambda r: r.video_id in gap_start and r.frame >= gap_start[r.video_id], axis=1)
    return pairs[keep]


def refuse(problems: list[Problem], on_error: str, source: Path, out: Path, nothing_left: bool) -> None:
    """Raise the one ``CaptureImportError`` the problems call for: any problem under ``on_error: fail``, a
    problem of the whole dataset under ``skip``, or no usable frame at all."""
    if problems and on_error == "fail":
        lines = "\n  ".join(p.line() for p in problems[:50])
        more = f"\n  ... and {len(problems) - 50} more" if len(problems) > 50 else ""
        raise CaptureImportError(
            f"{len(problems)} problem(s) in {source}:\n  {lines}{more}\nFix them, or set import.on_error: skip (cpdyn "
            "import --on-error skip) to leave the affected frames out."
        )
    dataset_problems = [p for p in problems if p.scope == "dataset"]
    if dataset_problems and on_error == "skip":
        lines = "\n  ".join(p.line() for p in dataset_problems)
        raise CaptureImportError(f"problems that skipping cannot fix in {source}:\n  {lines}")
    if nothing_left:
        raise CaptureImportError(
            f"{source}: no usable frames remain after validation; see the problems listed in "
            f"{out / files.IMPORT_SUMMARY}"
        )


def build_manifest(pairs: pd.DataFrame, frames: pd.DataFrame, scan: Scan, images: dict) -> pd.DataFrame:
    """One row per kept frame: its video, garment, labels, time, phase, files and image facts."""
    masks = frames[frames.modality == "mask"].set_index(["video_id", "frame"])["path"]
    info_by_path = {p: images[p] for p in pairs["depth"]}
    labels = scan.labels
    manifest = (
        pd.DataFrame(
            {
                "video_id": pairs["video_id"].values,
                "garment": pairs["garment"].values,
                "shape": pairs["shape"].values,
                "weight_class": [labels.get(g, {}).get("weight_class", "unknown") for g in pairs["garment"]],
                "grams": [labels.get(g, {}).get("grams", float("nan")) for g in pairs["garment"]],
                "drop": pairs["drop"].values,
                "frame": pairs["frame"].values,
                "timestamp_s": np.round((pairs["frame"].values - 1) / scan.fps, 6),
                "phase": ground_truth_phases(pairs, scan.layout),
                "rgb_path": pairs["rgb"].values,
                "depth_path": pairs["depth"].values,
                "mask_path": [masks.get((v, f), "") for v, f in zip(pairs["video_id"], pairs["frame"], strict=True)],
                "depth_bits": [info_by_path[p]["bits"] for p in pairs["depth"]],
                "width": [info_by_path[p]["width"] for p in pairs["depth"]],
                "height": [info_by_path[p]["height"] for p in pairs["depth"]],
            }
        )
        .sort_values(
            ["shape", "garment", "drop", "frame"], key=lambda c: c.map(SHAPES.index) if c.name == "shape" else c
        )
        .reset_index(drop=True)
    )
    manifest.insert(0, "layout", scan.layout)
    return manifest


def video_table(manifest: pd.DataFrame) -> pd.DataFrame:
    """One row per drop of the manifest."""
    return (
        manifest.groupby(["video_id", "garment", "shape", "weight_class", "drop"], sort=False)
        .agg(
            grams=("grams", "first"),
            frames=("frame", "count"),
            first_frame=("frame", "min"),
            last_frame=("frame", "max"),
            duration_s=("timestamp_s", lambda t: round(float(t.max() - t.min()), 4)),
            depth_bits=("depth_bits", "first"),
        )
        .reset_index()
    )


def import_summary(
    scan: Scan,
    cfg: ImportConfig,
    source: Path,
    out: Path,
    manifest: pd.DataFrame,
    videos: pd.DataFrame,
    problems: list[Problem],
    bits_seen: list[int],
) -> dict:
    """``import_summary.json``: the counts, the rate, the labels' source and every skipped file with its reason."""
    skipped = [asdict(p) for p in problems]
    return {
        "layout": scan.layout,
        "source": str(source),
        "out": str(out),
        "label_source": scan.label_source,
        "frames": int(len(manifest)),
        "videos": int(len(videos)),
        "garments": int(manifest["garment"].nunique()),
        "fps": scan.fps,
        "resolution": f"{scan.expected_hw[1]}x{scan.expected_hw[0]}",
        "depth_bits": bits_seen,
        "on_error": cfg.on_error,
        "skipped_count": len(skipped),
        "skipped": skipped,
        "garments_without_weight": sorted(set(manifest.garment) - set(scan.labels)),
        "videos_per_shape": {s: int((videos["shape"] == s).sum()) for s in SHAPES},
        "videos_per_weight_class": {
            w: int((videos["weight_class"] == w).sum())
            for w in (*WEIGHT_CLASSES, "unknown")
            if (videos["weight_class"] == w).any()
        },
    }


def ground_truth_phases(pairs: pd.DataFrame, layout: str) -> list[str]:
    """Each frame's phase of the drop (``cpdyn.capture_import.drop_truth.drop_phases``: approach, lift, hold, fall,
    settled) from the simulator's ``frames.csv`` beside a raw drop's ``rgb/`` folder; "" where there
    is none (the published release, or captures without ground truth)."""
    from cpdyn.capture_import.drop_truth import drop_phases

    phases = [""] * len(pairs)
    if layout != "raw" or pairs.empty:
        return phases
    drop_dirs = pairs["rgb"].map(lambda p: str(Path(p).parent.parent))
    for folder, idx in pairs.groupby(drop_dirs.values).indices.items():
        path = Path(folder) / files.DROP_TRUTH
        if not path.is_file():
            continue
        fix = "regenerate the drop with cpdyn synth, or delete the file (it only labels the phases of the drop)"
        try:
            truth = pd.read_csv(path)
            frame_numbers = truth["frame"].astype(int).to_numpy()
            truth["centroid_height_m"].astype(float)
            truth["timestamp_s"].astype(float)
            phase_of = drop_phases(truth)
        except (KeyError, ValueError, TypeError, pd.errors.ParserError, pd.errors.EmptyDataError) as err:
            raise CaptureImportError(
                f"{path}: the simulator's ground truth cannot be read ({type(err).__name__}: {err}); it needs the "
                f"columns frame, timestamp_s, phase and centroid_height_m: {fix}"
            ) from None
        steps = np.diff(frame_numbers)
        if len(steps) and not (steps > 0).all():
            i = int(np.flatnonzero(steps <= 0)[0])
            raise CaptureImportError(
                f"{path}: line {i + 3}: frame {frame_numbers[i + 1]} follows frame {frame_numbers[i]}; the rows must "
                f"be in frame order, one per frame (the phases are read in order): {fix}"
            )
        by_frame = dict(zip(frame_numbers, phase_of, strict=True))
        for i in idx:
            phases[i] = by_frame.get(int(pairs["frame"].iloc[i]), "")
    return phases


def check_out(source: Path, out: Path) -> None:
    """``out`` may not be the source or inside it, nor a file, nor a folder of other files (it is replaced whole)."""
    src = source.resolve()
    try:
        dst = out.resolve()
    except (RuntimeError, OSError) as err:  # a symbolic link loop (RuntimeError on Python 3.11, OSError later)
        target = os.readlink(out) if out.is_symlink() else str(err)
        raise CaptureImportError(
            f"--out {out} is a symbolic link loop ({out} -> {target}); remove the link or give another output "
            "folder (e.g. build/import)"
        ) from None
    if dst == src or dst.is_relative_to(src):
        raise CaptureImportError(
            f"--out {out} is inside the source {source}: the source is never written to; "
            "choose an output folder outside it (e.g. build/import)"
        )
    if out.exists() and not out.is_dir():
        raise CaptureImportError(f"--out {out} is a file; give a folder for the manifest (e.g. build/import)")
    if out.is_dir():
        others = sorted(p.name for p in out.iterdir() if p.name not in files.IMPORT_OUTPUTS)
        if others:
            shown = ", ".join(others[:5]) + (" ..." if len(others) > 5 else "")
            raise CaptureImportError(
                f"--out {out} holds other files ({shown}); the import replaces the whole folder, "
                "so give an empty or new folder (e.g. build/import)"
            )
