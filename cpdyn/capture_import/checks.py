"""The import's checks: pure functions from what the scan found to the problems in it.

Each returns a list of ``Problem`` (empty: nothing wrong) and writes nothing; ``run`` decides from the
problems' scopes what is left out.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pandas as pd

from cpdyn import stage_files as files
from cpdyn.capture_import.label_files import catalogue_garments
from cpdyn.capture_import.layouts import declared_drops, video_id
from cpdyn.capture_import.problems import Problem, frame_problem
from cpdyn.labels import garment_id

RESTORE_OR_SKIP = "restore the file from the original capture, or set import.on_error: skip to leave this frame out"


def check_frames(
    frames: pd.DataFrame, images: dict[str, dict], layout: str, expected_hw: tuple[int, int], depth_bits: str
) -> list[Problem]:
    """Per frame number of each video: one depth and one RGB file (``pairing_problems``), and each image
    decodes at the capture's resolution with its modality's channels and bit depth, a depth frame holding
    some reading (``images``: ``images.inspect_image`` per path)."""
    problems = []
    for (vid, frame), group in frames.groupby(["video_id", "frame"], sort=True):
        problems += pairing_problems(group, vid, frame)
        for row in group.itertuples():
            info = images.get(row.path)
            problem = None if info is None else _image_problem(row, info, layout, expected_hw, depth_bits)
            if problem is not None:
                problems.append(problem)
    return problems


def pairing_problems(group: pd.DataFrame, vid: str, frame: int) -> list[Problem]:
    """The files of one frame number of a video: exactly one depth and one RGB file."""
    problems = []
    mods = group["modality"].tolist()
    if "depth" not in mods and "rgb" not in mods:  # a mask alone
        reason = f"mask frame {frame} of {vid} has no depth and no rgb frame"
        fix = "add the missing depth and RGB files, or remove the mask"
        return [frame_problem(group["path"].iloc[0], reason, fix, vid, frame)]
    for modality in ("depth", "rgb"):
        count = mods.count(modality)
        if count == 0:
            other = "rgb" if modality == "depth" else "depth"
            path = group.loc[group.modality == other, "path"].iloc[0]
            reason = f"{other} frame {frame} of {vid} has no {modality} frame"
            fix = f"add the missing {modality} file or remove this one"
            problems.append(frame_problem(path, reason, fix, vid, frame))
        elif count > 1:
            dup = group.loc[group.modality == modality, "path"].tolist()
            for path in dup:
                reason = f"duplicate {modality} frame {frame} of {vid} (also {', '.join(d for d in dup if d != path)})"
                problems.append(frame_problem(path, reason, "keep exactly one file per frame number", vid, frame))
    return problems


def _image_problem(row, info: dict, layout: str, expected_hw, depth_bits: str) -> Problem | None:
    vid, frame = row.video_id, row.frame
    if not info["ok"]:
        return frame_problem(row.path, info["reason"], RESTORE_OR_SKIP, vid, frame)
    if row.modality == "mask":
        return None
    if (info["height"], info["width"]) != tuple(expected_hw):
        reason = (
            f"resolution {info['width']}x{info['height']} differs from the expected {expected_hw[1]}x{expected_hw[0]}"
        )
        fix = (
            "re-export the frame at the capture resolution"
            if layout == "raw"
            else "the release frames are 640x480; re-export this one"
        )
        return frame_problem(row.path, reason, fix, vid, frame)
    channels = _channel_problem(row.path, row.modality, info, vid, frame)
    if channels is not None or row.modality != "depth":
        return channels
    return _depth_problem(row.path, info, layout == "raw" or depth_bits == "16", depth_bits, vid, frame)


def _depth_problem(path: str, info: dict, want16: bool, depth_bits: str, vid: str, frame: int) -> Problem | None:
    """A depth frame's bit depth is the one expected, and it has at least one reading."""
    if info["bits"] == 8 and want16:
        reason = "8-bit depth where 16-bit (uint16 millimetres) is expected"
        fix = "export depth as 16-bit PNG, or set import.release_depth_bits: auto for 8-bit release files"
        return frame_problem(path, reason, fix, vid, frame)
    if info["bits"] == 16 and depth_bits == "8":
        return frame_problem(
            path, "16-bit depth where 8-bit is expected", "set import.release_depth_bits: auto or 16", vid, frame
        )
    if info["all_zero"]:
        reason = "depth frame is all zeros (no reading at all)"
        return frame_problem(path, reason, "re-capture the frame or set import.on_error: skip", vid, frame)
    return None


def _channel_problem(path: str, modality: str, info: dict, vid: str, frame: int) -> Problem | None:
    """A depth frame must hold one value per pixel (the same value in every channel will do: grey stored as
    colour), an RGB frame colour: else the problem."""
    if modality == "depth" and not info["grey"]:
        reason = (
            f"depth frame has {info['channels']} different channels where depth is one value per pixel "
            "(millimetres); the segmentation would read only the first"
        )
        return frame_problem(path, reason, "export depth as a single-channel (grayscale) PNG", vid, frame)
    if modality == "rgb" and info["channels"] < 3:
        reason = "RGB frame is grayscale (1 channel): the segmentation finds the green background by its hue"
        return frame_problem(path, reason, "export the RGB frame in colour (3 channels)", vid, frame)
    return None


def mixed_bit_depths(source: Path, frames: pd.DataFrame, images: dict, problems: list[Problem]) -> tuple[list, list]:
    """The bit depths of the depth files not already refused, and a problem if they mix 8 and 16 bits (release
    files may be either, but one dataset has one)."""
    flagged = {p.path for p in problems}
    depth_paths = [p for p in frames.loc[frames.modality == "depth", "path"] if p not in flagged and images[p]["ok"]]
    bits_seen = sorted({images[p]["bits"] for p in depth_paths})
    if len(bits_seen) < 2:
        return bits_seen, []
    reason = f"depth files mix {bits_seen[0]}-bit and {bits_seen[1]}-bit PNGs"
    return bits_seen, [Problem(str(source), reason, "export all depth frames with one bit depth", "dataset")]


def missing_drops(source: Path, session: dict, rows: list[dict]) -> list[Problem]:
    """Drops that ``session.json`` and ``catalogue.csv`` declare but the folder lacks (an interrupted synth run)."""
    drops = declared_drops(session)
    frames_per_drop = session.get("frames_per_drop")
    catalogue = source / files.CATALOGUE
    if not drops or not catalogue.is_file():
        return []
    present: dict[str, set[int]] = {}
    for r in rows:
        if r["modality"] == "depth":
            present.setdefault(r["video_id"], set()).add(r["frame"])
    problems = []
    for g in catalogue_garments(catalogue):
        m = re.fullmatch(r"([a-z]+)_(\d+)", g)
        if not m:
            continue
        for k in range(1, drops + 1):
            vid = video_id(m[1], int(m[2]), k)
            have = len(present.get(vid, ()))
            if have == 0:
                reason = f"drop {k} of {g} is missing: session.json declares {drops} drops per garment"
            elif frames_per_drop and have < frames_per_drop:
                reason = f"drop {k} of {g} has {have} of the {frames_per_drop} frames session.json declares"
            else:
                continue
            fix = "rerun the same cpdyn synth command to finish the session, or set import.on_error: skip"
            problems.append(
                Problem(str(source / g / f"move{k}"), reason + " (an interrupted cpdyn synth run?)", fix, "video", vid)
            )
    return problems


def short_videos(pairs: pd.DataFrame, min_frames: int) -> list[Problem]:
    """Videos left with fewer usable frames than ``min_frames`` (an LSTM window and the frame it predicts)."""
    problems = []
    lengths = pairs.groupby("video_id")["frame"].count()
    for vid, n in lengths[lengths < min_frames].items():
        folder = str(Path(pairs.loc[pairs.video_id == vid, "depth"].iloc[0]).parent)
        reason = f"video {vid} has {n} usable frame(s), fewer than the {min_frames} an LSTM window needs"
        problems.append(Problem(folder, reason, "capture a longer video, or lower import.min_frames", "video", vid))
    return problems


def unlisted_garments(rows: list[dict], labels: dict, catalogue: str) -> list[Problem]:
    """A problem for every garment of the scan that the catalogue giving the weights does not list."""
    return [
        Problem(
            catalogue,
            f"garment {g} has no weight label: the catalogue does not list it",
            "add a row for it to the catalogue, or set import.on_error: skip to leave its videos out",
            "garment",
            g,
        )
        for g in sorted({garment_id(r["shape"], r["number"]) for r in rows} - set(labels))
    ]


def check_numbering(frames: pd.DataFrame, listed: set[tuple[str, int]] = frozenset()) -> list[Problem]:
    """Gaps in each video's frame numbers; frames already refused (``listed``: (video, frame)) are no gap."""
    problems = []
    for vid, group in frames[frames.modality == "depth"].groupby("video_id"):
        numbers = group["frame"].unique()
        numbers = np.union1d(numbers, np.array([f for v, f in listed if v == vid and f < numbers.max()], dtype=int))
        expected = np.arange(1, numbers.max() + 1)
        missing = np.setdiff1d(expected, numbers)
        if len(missing):
            shown = ", ".join(str(int(x)) for x in missing[:10]) + (" ..." if len(missing) > 10 else "")
            folder = str(Path(group["path"].iloc[0]).parent)
            problems.append(
                Problem(
                    folder,
                    f"video {vid} has a gap in its frame numbering: frame(s) {shown} missing",
                    "restore the missing frames, or set import.on_error: skip to keep only the frames before the gap",
                    "gap",
                    vid,
                    int(missing[0]),
                )
            )
    return problems


def left_out_with(frames: pd.DataFrame, kept: pd.DataFrame, problems: list[Problem]) -> list[Problem]:
    """One row for every file that is left out only because its frame or video was: nothing goes silently."""
    listed = {p.path for p in problems}
    kept_paths = set(kept["depth"]) | set(kept["rgb"])
    first_reason: dict[tuple, str] = {}
    for p in problems:
        first_reason.setdefault((p.video_id, p.frame), p.reason)
        first_reason.setdefault((p.video_id, None), p.reason)
    out = []
    for row in frames[frames.modality != "mask"].itertuples():
        if row.path in kept_paths or row.path in listed:
            continue
        garment = garment_id(row.shape, row.number)
        why = (
            first_reason.get((row.video_id, row.frame))
            or first_reason.get((row.video_id, None))
            or first_reason.get((garment, None), "")
        )
        out.append(
            Problem(
                row.path,
                f"left out with frame {row.frame} of {row.video_id}: {why}",
                "see the problem listed for that frame or video",
                "companion",
                row.video_id,
                row.frame,
            )
        )
    return out


def unmatched_folders(source: Path, garments: list[str]) -> list[Problem]:
    """A problem for every folder of a raw source whose name is no garment name (``<shape>_<number>``): its
    captures would be left out unsaid. The closest of ``garments`` (the catalogue's, else the scan's) is named."""
    import difflib

    from cpdyn.capture_import.layouts import RAW_GARMENT

    problems = []
    for p in sorted(source.iterdir()):
        if p.name.startswith(".") or not p.is_dir() or RAW_GARMENT.fullmatch(p.name):
            continue
        guess = difflib.get_close_matches(re.sub(r"[^a-z0-9]+", "_", p.name.lower()), garments, n=1, cutoff=0.5)
        reason = (
            f"folder {p.name} matches no garment name, so none of its captures is imported: a raw source holds "
            "<shape>_<number>/<drop> folders (e.g. pant_1/move1)"
            + (f"; the closest garment is {guess[0]}" if guess else "")
        )
        fix = (
            f"rename it to {guess[0]}" if guess else "rename it to <shape>_<number>"
        ) + ", or move it out of the source"
        problems.append(Problem(str(p), reason, fix, "garment", p.name))
    return problems


def garments_without_drops(source: Path, labels: dict, rows: list[dict], problems: list[Problem]) -> list[Problem]:
    """A problem for every garment of the catalogue with no drop in the source (unless a problem already names one
    of its drops): a catalogue lists the garments the study expects."""
    found = {garment_id(r["shape"], r["number"]) for r in rows}
    named = {str(p.video_id).rsplit("_move", 1)[0] for p in problems if p.video_id}
    return [
        Problem(
            str(source),
            f"garment {g} of the catalogue has no drop in the source (no folder {g}/move<k>)",
            f"add its captures as {g}/move1, ..., rename its folder to {g}, or remove it from the catalogue",
            "garment",
            g,
        )
        for g in sorted(set(labels) - found - named)
    ]
