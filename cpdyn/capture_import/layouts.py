"""The two layouts of captures, found in a folder and scanned into one row per frame file.

* ``raw``: capture sessions as ``cpdyn synth`` writes them (``cpdyn.synth.generate``):
  ``{shape}_{n}/move{k}/{rgb,depth,mask}/{frame:03d}.{png,jpg}`` plus ``catalogue.csv`` and ``session.json``.
* ``release``: the published dataset: flat folders of ``{shape}_{n}_move{k}_{frame:03d}_{depth,rgb}_masked.png``,
  optionally with the split CSVs.

Links that leave the source folder or loop are problems, never followed; only regular files are read.
"""

from __future__ import annotations

import errno
import json
import os
import re
from pathlib import Path

import numpy as np

from cpdyn import stage_files as files
from cpdyn.capture_import.problems import CaptureImportError, Problem, frame_problem
from cpdyn.labels import SHAPES

RELEASE_NAME = re.compile(
    r"^(?P<shape>[A-Za-z]+)_(?P<n>\d+)_move(?P<k>\d+)_(?P<frame>\d+)_(?P<modality>depth|rgb)_masked\.png$"
)


RAW_FRAME = re.compile(r"^(?P<frame>\d+)\.(?P<ext>png|jpg|jpeg)$", re.IGNORECASE)
RAW_GARMENT = re.compile(r"^(?P<shape>[A-Za-z]+)_(?P<n>\d+)$")  # a raw source's garment folder: <shape>_<number>


RELEASE_RESOLUTION = (480, 640)  # height, width


RELEASE_FPS = 30.0


MAX_FRAME_NUMBER = 100_000  # frame numbers above this (or above session.json's frames_per_drop) are refused


def detect_layout(source: Path) -> str:
    if not source.exists():
        raise CaptureImportError(
            f"{source}: the capture folder does not exist; check import.source in params.yaml or the SOURCE argument"
        )
    if not source.is_dir():
        raise CaptureImportError(
            f"{source}: is a file, not a capture folder; point the import at the folder that holds the captures"
        )
    if (source / files.SESSION).exists() or any(source.glob("*_*/move*/depth")):
        return "raw"
    for _root, _dirs, names in os.walk(source):
        if any(RELEASE_NAME.match(f) for f in names):
            return "release"
    raise CaptureImportError(
        f"{source}: no captures found (the folder is empty or holds neither cpdyn raw sessions "
        f"'{{shape}}_{{n}}/move{{k}}/depth/001.png' nor release files "
        f"'{{shape}}_{{n}}_move{{k}}_001_depth_masked.png'); "
        f"generate a sample with 'cpdyn synth --out {source}' or point the import at your dataset"
    )


def video_id(shape: str, n: int, k: int) -> str:
    return f"{shape}_{n}_move{k}"


SESSION_NUMBERS = {"width": (int, 16), "height": (int, 16), "fps": (float, 0.0), "frames_per_drop": (int, 1)}


def read_session(source: Path) -> dict:
    """``session.json`` of a raw capture folder ({} without one), its numbers checked: width and height
    whole numbers >= 16, fps > 0, frames_per_drop >= 1, and the synth config's drop count >= 1."""
    path = source / files.SESSION
    if not path.exists():
        return {}
    fix = "restore it from the original captures, or regenerate them with cpdyn synth"
    try:
        session = json.loads(path.read_text(encoding="utf-8-sig"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CaptureImportError(f"{path}: is not valid UTF-8 JSON ({exc}); {fix}") from None
    if not isinstance(session, dict):
        raise CaptureImportError(f"{path}: must be a JSON object, got a {type(session).__name__}; {fix}")
    for key, (kind, low) in SESSION_NUMBERS.items():
        if key not in session:
            continue
        value = session[key]
        ok = isinstance(value, (int, float)) and not isinstance(value, bool) and np.isfinite(value) and value >= low
        ok = ok and (kind is float and value > 0 or kind is int and float(value).is_integer())
        if not ok:
            need = "a number > 0" if kind is float else f"a whole number >= {low}"
            raise CaptureImportError(f"{path}: {key!r} must be {need}, got {value!r}; {fix}")
    drops = declared_drops(session)
    if drops is not None and not (isinstance(drops, int) and not isinstance(drops, bool) and drops >= 1):
        raise CaptureImportError(f"{path}: config.drops must be a whole number >= 1, got {drops!r}; {fix}")
    return session


def declared_drops(session: dict):
    """The drops per garment a synth session's ``session.json`` declares (``config.drops``), or None."""
    config = session.get("config")
    return config.get("drops") if isinstance(config, dict) else None


def link_refused(p: Path, root: Path) -> str | None:
    """Why a file or folder under the source is not followed: a symbolic link that leaves the source
    folder ``root`` (resolved), or one that loops; None for anything else."""
    try:
        target = Path(os.path.realpath(p, strict=True))
    except OSError as exc:  # ELOOP (a loop) or ENOENT (a dangling link)
        if p.is_symlink():
            kind = "a symbolic link loop" if exc.errno == errno.ELOOP else "a dangling symbolic link"
            return f"is {kind} ({os.readlink(p)})"
        return None
    if not target.is_relative_to(root):
        return f"is a symbolic link to {target}, outside the source folder {root}"
    return None


def _refused(f: Path, root: Path) -> str | None:
    """Why a frame file is not read: a link that leaves the source or loops, or not a regular file (None: it
    may be read)."""
    why = link_refused(f, root)
    if why is not None:
        return why
    if not f.is_file():
        return "is not a regular file (a FIFO, device or folder)"
    return None


def _folders(parent: Path, root: Path, problems: list, name: re.Pattern, scope: str) -> list[Path]:
    """The sub-folders of ``parent`` whose names match ``name``, sorted; one that is a link leaving the
    source (or a loop) is a problem, not followed."""
    out = []
    for p in sorted(parent.iterdir()):
        if p.name.startswith(".") or not name.fullmatch(p.name):
            continue
        why = link_refused(p, root)
        if why is not None:
            problems.append(Problem(str(p), why, "copy the folder into the source instead of linking it", scope))
            continue
        if p.is_dir():
            out.append(p)
    return out


def _frame_bound_problem(path: Path, vid: str, frame: int, bound: int, where: str) -> Problem:
    if frame < 1:
        return Problem(
            str(path),
            f"frame number {frame}: frames are numbered from 1 (001), and the timestamps count from frame 1",
            "renumber the video's frames from 001",
            "frame",
            vid,
            frame,
        )
    return Problem(
        str(path),
        f"frame number {frame} is above the {bound} frames {where}",
        "rename the file to its frame number, or remove it",
        "frame",
        vid,
        frame,
    )


def _row(vid: str, shape: str, number: int, drop: int, frame: int, modality: str, path: Path) -> dict:
    """One found frame file: a row of the scan (both layouts)."""
    return dict(video_id=vid, shape=shape, number=number, drop=drop, frame=frame, modality=modality, path=str(path))


def scan_raw(source: Path, videos: set[str] | None = None) -> tuple[list[dict], list[Problem], dict]:
    """Rows of (video, frame, modality, path) for the raw layout, plus problems and ``session.json``; with
    ``videos``, of those drops alone (the other drops' folders are not listed)."""
    session = read_session(source)
    root = source.resolve()
    bound = int(session.get("frames_per_drop", MAX_FRAME_NUMBER))
    where = "per drop that session.json declares" if "frames_per_drop" in session else "cpdyn accepts per video"
    rows, problems, seen = [], [], []
    garment_dir = RAW_GARMENT
    for name in (files.SESSION, files.CATALOGUE):
        why = link_refused(source / name, root)
        if why is not None:
            raise CaptureImportError(f"{source / name}: {why}; copy the file into the source instead of linking it")
    for gdir in _folders(source, root, problems, garment_dir, "dataset"):
        m = garment_dir.match(gdir.name)
        shape, n = m["shape"].lower(), int(m["n"])
        for mdir in _folders(gdir, root, problems, re.compile(r"move\d+"), "dataset"):
            drop = (shape, n, int(mdir.name[4:]))
            vid = video_id(*drop)
            seen.append(vid)
            if videos is not None and vid not in videos:
                continue
            if shape not in SHAPES:
                reason, fix = f"unknown shape name {shape!r}", f"rename the folder to one of {', '.join(SHAPES)}"
                problems.append(Problem(str(mdir), reason, fix, "video", vid))
            for part in ("rgb", "depth", "mask", files.DROP_TRUTH):
                why = link_refused(mdir / part, root)
                if why is not None:
                    fix = "copy it into the source instead of linking it"
                    problems.append(Problem(str(mdir / part), why, fix, "video", vid))
            for modality in ("rgb", "depth", "mask"):
                if (mdir / modality).is_dir() and not link_refused(mdir / modality, root):
                    _scan_raw_frames(mdir / modality, root, drop, modality, (bound, where), rows, problems)
    if videos is not None:
        check_videos_present(videos, set(seen), source)
    return rows, problems, session


def check_videos_present(videos: set[str], have: set[str], source: Path) -> None:
    """A ``CaptureImportError`` naming the first of ``videos`` the source lacks and some it ``have``s."""
    missing = sorted(set(videos) - have)
    if missing:
        raise CaptureImportError(
            f"video {missing[0]!r} is not in {source}; it has {', '.join(sorted(have)[:8])} ... (give one of them)"
        )


def _scan_raw_frames(
    folder: Path, root: Path, drop: tuple, modality: str, bound: tuple[int, str], rows: list, problems: list
) -> None:
    """The frame files of one modality folder of a raw drop into ``rows``, refused ones into ``problems``."""
    vid = video_id(*drop)
    for f in sorted(folder.iterdir()):
        fm = RAW_FRAME.match(f.name)
        if not fm:
            continue
        frame = int(fm["frame"])
        if not 1 <= frame <= bound[0]:
            problems.append(_frame_bound_problem(f, vid, frame, *bound))
            continue
        why = _refused(f, root)
        if why is not None:
            problems.append(frame_problem(str(f), why, "replace it with the image file itself", vid, frame))
            continue
        rows.append(_row(vid, *drop, frame, modality, f))


def scan_release(source: Path) -> tuple[list[dict], list[Problem], list[Path]]:
    """Rows of (video, frame, modality, path) for the release layout, plus problems and the CSV files found."""
    rows, problems, csvs = [], [], []
    top = source.resolve()
    seen = set()
    for root, dirs, names in os.walk(source, followlinks=True):  # links inside the source are followed, once
        seen.add(os.path.realpath(root))
        kept = []
        for d in sorted(d for d in dirs if not d.startswith(".")):
            why = link_refused(Path(root) / d, top)
            if why is not None:
                fix = "copy the folder into the source instead of linking it"
                problems.append(Problem(str(Path(root) / d), why, fix, "dataset"))
            elif os.path.realpath(Path(root) / d) not in seen:
                kept.append(d)
        dirs[:] = kept
        for f in sorted(names):
            path = Path(root) / f
            if f.lower().endswith(".csv"):
                if _refused(path, top) is None:
                    csvs.append(path)
                continue
            m = RELEASE_NAME.match(f)
            if m:
                _scan_release_frame(path, m, top, rows, problems)
    return rows, problems, csvs


def _scan_release_frame(path: Path, m: re.Match, top: Path, rows: list, problems: list) -> None:
    shape, n, k, frame = m["shape"].lower(), int(m["n"]), int(m["k"]), int(m["frame"])
    vid = video_id(shape, n, k)
    if not 1 <= frame <= MAX_FRAME_NUMBER:
        problems.append(_frame_bound_problem(path, vid, frame, MAX_FRAME_NUMBER, "cpdyn accepts per video"))
        return
    why = _refused(path, top)
    if why is not None:
        problems.append(frame_problem(str(path), why, "replace it with the image file itself", vid, frame))
        return
    if shape not in SHAPES:
        reason = f"unknown shape name {m['shape']!r} in the file name"
        problems.append(Problem(str(path), reason, f"rename it to one of {', '.join(SHAPES)}", "video", vid))
    rows.append(_row(vid, shape, n, k, frame, m["modality"], path))
