"""Step 1, capture import: find every RGB-D frame, validate it, and write a manifest.

Two layouts are detected automatically:

* ``raw``: capture sessions as ``cpdyn synth`` writes them (see ``cpdyn.synth.generate``):
  ``{shape}_{n}/move{k}/{rgb,depth,mask}/{frame:03d}.{png,jpg}`` plus ``catalogue.csv``
  and ``session.json``.
* ``release``: the published dataset: flat folders of
  ``{shape}_{n}_move{k}_{frame:03d}_{depth,rgb}_masked.png``, optionally with the split
  CSVs (``Name,Clothing,Category,Weight,ID,No,ID_W``), e.g. the original repository's
  ``Database/Real/{depth,rgb}/`` and ``csv_clothes/real/{depth,rgb}/LOOD_*_full.csv``.

The source is only read, never modified. Problems are collected as ``Problem`` rows;
``on_error="fail"`` raises one ``CaptureImportError`` listing them, ``"skip"`` drops the
affected frames or videos and lists every skipped file with its reason.
"""

from __future__ import annotations

import errno
import functools
import json
import os
import re
import struct
from dataclasses import asdict, dataclass, field
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
from tqdm.auto import tqdm

from cpdyn import tables
from cpdyn.atomic import atomic_dir, write_csv, write_json
from cpdyn.errors import CpdynError, check_path_text
from cpdyn.labels import NUMBER_WORDS, SHAPES, WEIGHT_CLASSES, garment_id, weight_class_from_grams
from cpdyn.workers import process_pool

RELEASE_NAME = re.compile(
    r"^(?P<shape>[A-Za-z]+)_(?P<n>\d+)_move(?P<k>\d+)_(?P<frame>\d+)_(?P<modality>depth|rgb)_masked\.png$"
)
RELEASE_CSV_HEADER = ["Name", "Clothing", "Category", "Weight", "ID", "No", "ID_W"]
RAW_FRAME = re.compile(r"^(?P<frame>\d+)\.(?P<ext>png|jpg|jpeg)$", re.IGNORECASE)
RELEASE_RESOLUTION = (480, 640)  # height, width
RELEASE_FPS = 30.0
MAX_IMAGE_PIXELS = 4096 * 4096  # an image that declares more is refused before it is decoded (import.max_image_pixels)
MAX_FRAME_NUMBER = 100_000  # frame numbers above this (or above session.json's frames_per_drop) are refused
IMPORT_OUTPUTS = ("manifest.csv", "videos.csv", "import_summary.json")


class CaptureImportError(CpdynError):
    pass


@dataclass(frozen=True)
class Problem:
    path: str
    reason: str
    fix: str
    scope: str = "frame"  # frame | video | dataset
    video_id: str = ""
    frame: int = -1

    def line(self) -> str:
        return f"{self.path}: {self.reason} ({self.fix})"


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
            text += f"; skipped {len(self.problems)} problem(s), listed in {s['out']}/import_summary.json"
        return text


# --------------------------------------------------------------------------- images


def declared_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) an image file declares in its header (PNG IHDR, JPEG SOFn), read before any decoding."""
    if data.startswith(b"\x89PNG\r\n\x1a\n") and len(data) >= 24 and data[12:16] == b"IHDR":
        return struct.unpack(">II", data[16:24])
    if data.startswith(b"\xff\xd8"):
        i = 2
        while i + 9 < len(data):
            if data[i] != 0xFF:
                return None
            marker = data[i + 1]
            if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:  # markers without a length
                i += 2
                continue
            length = struct.unpack(">H", data[i + 2 : i + 4])[0]
            if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):  # start of frame
                height, width = struct.unpack(">HH", data[i + 5 : i + 9])
                return width, height
            i += 2 + length
    return None


def inspect_image(path: str, max_pixels: int = MAX_IMAGE_PIXELS) -> dict:
    """Decode one image file and report what it is; never raises. Only regular files are opened, and an
    image whose header declares more than ``max_pixels`` pixels is refused before it is decoded."""
    info = {
        "path": path,
        "ok": False,
        "reason": "",
        "height": 0,
        "width": 0,
        "bits": 0,
        "channels": 0,
        "grey": False,
        "all_zero": False,
    }
    try:
        if not os.path.isfile(path):  # a FIFO or a device would block or never end
            info["reason"] = "is not a regular file (a FIFO, device or folder)"
            return info
        with open(path, "rb") as fh:
            data = fh.read()
    except OSError as exc:
        info["reason"] = f"cannot be read ({exc.strerror})"
        return info
    lower = path.lower()
    if lower.endswith(".png") and (not data.startswith(b"\x89PNG\r\n\x1a\n") or b"IEND" not in data[-12:]):
        info["reason"] = "is a truncated or corrupt PNG (no PNG signature or no IEND chunk at the end)"
        return info
    if lower.endswith((".jpg", ".jpeg")) and (
        not data.startswith(b"\xff\xd8") or not data.rstrip(b"\x00").endswith(b"\xff\xd9")
    ):
        info["reason"] = "is a truncated or corrupt JPEG (missing start or end marker)"
        return info
    size = declared_size(data)
    if size is None:
        info["reason"] = "has no readable PNG or JPEG header (corrupt file)"
        return info
    if size[0] * size[1] > max_pixels or 0 in size:
        info["reason"] = (
            f"declares {size[0]}x{size[1]} pixels: not decoded, the limit is {max_pixels} pixels "
            "(import.max_image_pixels)"
        )
        return info
    img, warning = _decode_jpeg(data) if data.startswith(b"\xff\xd8") else (_imdecode(data), "")
    if img is None:
        info["reason"] = "cannot be decoded as an image (corrupt file)"
        return info
    if warning:
        info["reason"] = f"is a corrupt image: the decoder warns {warning!r} (part of the picture is made up)"
        return info
    info.update(
        ok=True,
        height=int(img.shape[0]),
        width=int(img.shape[1]),
        bits=int(img.dtype.itemsize * 8),
        channels=1 if img.ndim == 2 else int(img.shape[2]),
        grey=img.ndim == 2 or bool((img[..., :3] == img[..., :1]).all()),  # one value per pixel, maybe stored 3 times
        all_zero=not bool(img.any()),
    )
    return info


def _imdecode(data: bytes) -> np.ndarray | None:
    return cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)


def _decode_jpeg(data: bytes) -> tuple[np.ndarray | None, str]:
    """``cv2.imdecode`` of JPEG ``data``, and what the decoder printed: libjpeg's warnings ("Corrupt JPEG data:
    premature end of data segment") go to the process's stderr, and the picture it returns is then partly
    filled in, so a warning means a corrupt file."""
    import tempfile

    with tempfile.TemporaryFile() as sink:
        saved = os.dup(2)
        try:
            os.dup2(sink.fileno(), 2)
            img = _imdecode(data)
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        sink.seek(0)
        said = sink.read().decode("utf-8", "replace").strip()
    warning = next((line.strip() for line in said.splitlines() if re.search(r"corrupt|premature", line, re.I)), "")
    return img, warning


def _inspect_all(paths: list[str], workers: int, progress: bool, max_pixels: int = MAX_IMAGE_PIXELS) -> dict[str, dict]:
    inspect = functools.partial(inspect_image, max_pixels=max_pixels)
    if workers <= 1 or len(paths) < 64:
        return {p: inspect(p) for p in tqdm(paths, desc="import: check images", unit="img", disable=not progress)}
    with process_pool(workers) as pool:
        it = pool.map(inspect, paths, chunksize=64)
        return {
            p: r
            for p, r in zip(
                paths,
                tqdm(it, total=len(paths), desc="import: check images", unit="img", disable=not progress),
                strict=True,
            )
        }


# --------------------------------------------------------------------------- layouts


def detect_layout(source: Path) -> str:
    if not source.exists():
        raise CaptureImportError(
            f"{source}: the capture folder does not exist; check import.source in params.yaml or the SOURCE argument"
        )
    if not source.is_dir():
        raise CaptureImportError(
            f"{source}: is a file, not a capture folder; point the import at the folder that holds the captures"
        )
    if (source / "session.json").exists() or any(source.glob("*_*/move*/depth")):
        return "raw"
    for _root, _dirs, files in os.walk(source):
        if any(RELEASE_NAME.match(f) for f in files):
            return "release"
    raise CaptureImportError(
        f"{source}: no captures found (the folder is empty or holds neither cpdyn raw sessions "
        f"'{{shape}}_{{n}}/move{{k}}/depth/001.png' nor release files "
        f"'{{shape}}_{{n}}_move{{k}}_001_depth_masked.png'); "
        f"generate a sample with 'cpdyn synth --out {source}' or point the import at your dataset"
    )


def _video_id(shape: str, n: int, k: int) -> str:
    return f"{shape}_{n}_move{k}"


SESSION_NUMBERS = {"width": (int, 16), "height": (int, 16), "fps": (float, 0.0), "frames_per_drop": (int, 1)}


def read_session(source: Path) -> dict:
    """``session.json`` of a raw capture folder ({} without one), its numbers checked: width and height
    whole numbers >= 16, fps > 0, frames_per_drop >= 1, and the synth config's drop count >= 1."""
    path = source / "session.json"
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


def _link_refused(p: Path, root: Path) -> str | None:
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
    why = _link_refused(f, root)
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
        why = _link_refused(p, root)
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


def _missing_drops(source: Path, session: dict, rows: list[dict]) -> list[Problem]:
    """Drops that ``session.json`` and ``catalogue.csv`` declare but the folder lacks (an interrupted synth run)."""
    drops = declared_drops(session)
    frames_per_drop = session.get("frames_per_drop")
    catalogue = source / "catalogue.csv"
    if not drops or not catalogue.is_file():
        return []
    try:
        table = read_csv_strict(catalogue)
        garments = table[[c for c in table.columns if c.lower() == "garment"][0]].str.strip().tolist()
    except (CaptureImportError, IndexError):
        return []  # read_catalogue reports a broken catalogue
    present: dict[str, set[int]] = {}
    for r in rows:
        if r["modality"] == "depth":
            present.setdefault(r["video_id"], set()).add(r["frame"])
    problems = []
    for g in garments:
        m = re.fullmatch(r"([a-z]+)_(\d+)", g)
        if not m:
            continue
        for k in range(1, drops + 1):
            vid = _video_id(m[1], int(m[2]), k)
            have = len(present.get(vid, ()))
            if have == 0:
                reason = f"drop {k} of {g} is missing: session.json declares {drops} drops per garment"
            elif frames_per_drop and have < frames_per_drop:
                reason = f"drop {k} of {g} has {have} of the {frames_per_drop} frames session.json declares"
            else:
                continue
            problems.append(
                Problem(
                    str(source / g / f"move{k}"),
                    reason + " (an interrupted cpdyn synth run?)",
                    "rerun the same cpdyn synth command to finish the session, or set import.on_error: skip",
                    "video",
                    vid,
                )
            )
    return problems


def _row(video_id: str, shape: str, number: int, drop: int, frame: int, modality: str, path: Path) -> dict:
    """One found frame file: a row of the scan (both layouts)."""
    return dict(
        video_id=video_id, shape=shape, number=number, drop=drop, frame=frame, modality=modality, path=str(path)
    )


def _scan_raw(source: Path) -> tuple[list[dict], list[Problem], dict]:
    """Rows of (video, frame, modality, path) for the raw layout, plus problems and session info."""
    session = read_session(source)
    root = source.resolve()
    bound = int(session.get("frames_per_drop", MAX_FRAME_NUMBER))
    where = "per drop that session.json declares" if "frames_per_drop" in session else "cpdyn accepts per video"
    rows, problems = [], []
    garment_dir = re.compile(r"^(?P<shape>[A-Za-z]+)_(?P<n>\d+)$")
    for name in ("session.json", "catalogue.csv"):
        why = _link_refused(source / name, root)
        if why is not None:
            raise CaptureImportError(f"{source / name}: {why}; copy the file into the source instead of linking it")
    for gdir in _folders(source, root, problems, garment_dir, "dataset"):
        m = garment_dir.match(gdir.name)
        shape, n = m["shape"].lower(), int(m["n"])
        for mdir in _folders(gdir, root, problems, re.compile(r"move\d+"), "dataset"):
            k = int(mdir.name[4:])
            vid = _video_id(shape, n, k)
            if shape not in SHAPES:
                problems.append(
                    Problem(
                        str(mdir),
                        f"unknown shape name {shape!r}",
                        f"rename the folder to one of {', '.join(SHAPES)}",
                        "video",
                        vid,
                    )
                )
            for modality in ("rgb", "depth", "mask", "frames.csv"):
                why = _link_refused(mdir / modality, root)
                if why is not None:
                    problems.append(
                        Problem(
                            str(mdir / modality), why, "copy it into the source instead of linking it", "video", vid
                        )
                    )
            for modality in ("rgb", "depth", "mask"):
                mod_dir = mdir / modality
                if not mod_dir.is_dir() or _link_refused(mod_dir, root):
                    continue
                for f in sorted(mod_dir.iterdir()):
                    fm = RAW_FRAME.match(f.name)
                    if fm:
                        if not 1 <= int(fm["frame"]) <= bound:
                            problems.append(_frame_bound_problem(f, vid, int(fm["frame"]), bound, where))
                            continue
                        why = _refused(f, root)
                        if why is not None:
                            problems.append(
                                Problem(
                                    str(f), why, "replace it with the image file itself", "frame", vid, int(fm["frame"])
                                )
                            )
                            continue
                        rows.append(_row(vid, shape, n, k, int(fm["frame"]), modality, f))
    problems += _missing_drops(source, session, rows)
    return rows, problems, session


def _scan_release(source: Path) -> tuple[list[dict], list[Problem], list[Path]]:
    rows, problems, csvs = [], [], []
    top = source.resolve()
    seen = set()
    for root, dirs, files in os.walk(source, followlinks=True):  # links inside the source are followed, once
        seen.add(os.path.realpath(root))
        kept = []
        for d in sorted(d for d in dirs if not d.startswith(".")):
            why = _link_refused(Path(root) / d, top)
            if why is not None:
                problems.append(
                    Problem(
                        str(Path(root) / d), why, "copy the folder into the source instead of linking it", "dataset"
                    )
                )
            elif os.path.realpath(Path(root) / d) not in seen:
                kept.append(d)
        dirs[:] = kept
        for f in sorted(files):
            path = Path(root) / f
            if f.lower().endswith(".csv"):
                if _refused(path, top) is None:
                    csvs.append(path)
                continue
            m = RELEASE_NAME.match(f)
            if not m:
                continue
            shape, n, k = m["shape"].lower(), int(m["n"]), int(m["k"])
            vid = _video_id(shape, n, k)
            if not 1 <= int(m["frame"]) <= MAX_FRAME_NUMBER:
                problems.append(
                    _frame_bound_problem(path, vid, int(m["frame"]), MAX_FRAME_NUMBER, "cpdyn accepts per video")
                )
                continue
            why = _refused(path, top)
            if why is not None:
                problems.append(
                    Problem(str(path), why, "replace it with the image file itself", "frame", vid, int(m["frame"]))
                )
                continue
            if shape not in SHAPES:
                problems.append(
                    Problem(
                        str(path),
                        f"unknown shape name {m['shape']!r} in the file name",
                        f"rename it to one of {', '.join(SHAPES)}",
                        "video",
                        vid,
                    )
                )
            rows.append(_row(vid, shape, n, k, int(m["frame"]), m["modality"], path))
    return rows, problems, csvs


def read_csv_strict(path: Path) -> pd.DataFrame:
    """``cpdyn.tables.read_csv_strict``, its errors ``CaptureImportError``s."""
    return tables.read_csv_strict(path, CaptureImportError)


def read_release_csvs(csvs: list[Path]) -> tuple[dict[str, dict], list[Problem]]:
    """Labels per garment id (``pant_1``) from the release's split CSVs; conflicts are problems."""
    labels: dict[str, dict] = {}
    problems: list[Problem] = []
    wanted = [h.lower() for h in RELEASE_CSV_HEADER]
    for csv in csvs:
        try:
            with open(csv, newline="", encoding="utf-8-sig") as fh:
                header = [h.strip().lower() for h in fh.readline().strip().split(",")]
        except UnicodeDecodeError as exc:
            problems.append(
                Problem(
                    str(csv),
                    f"is not UTF-8 text ({exc.reason} at byte {exc.start})",
                    "save the CSV as UTF-8",
                    "dataset",
                )
            )
            continue
        if header != wanted:
            if {"name", "weight"} <= set(header):  # meant as a split file: a wrong header must not drop its labels
                problems.append(
                    Problem(
                        str(csv),
                        f"line 1: header {','.join(header)} is not the release split header "
                        f"{','.join(RELEASE_CSV_HEADER)}",
                        "give the file exactly these columns, in this order",
                        "dataset",
                    )
                )
            continue  # some other CSV (not a release split file)
        try:
            table = read_csv_strict(csv)
        except CaptureImportError as exc:
            problems.append(Problem(str(csv), f"cannot be read as CSV: {exc}", "fix the file's rows", "dataset"))
            continue
        table.columns = RELEASE_CSV_HEADER
        for line_no, row in enumerate(table.itertuples(index=False), start=2):
            m = RELEASE_NAME.match(str(row.Name))
            where = f"{csv}:{line_no}"
            if not m:
                problems.append(
                    Problem(
                        where, f"Name {row.Name!r} is not a release frame name", "fix the row or remove it", "dataset"
                    )
                )
                continue
            shape, n = m["shape"].lower(), int(m["n"])
            gid = garment_id(shape, n)
            weight = str(row.Weight).strip().lower()
            checks = [
                (
                    str(row.Category).strip().lower() == shape,
                    f"Category {row.Category!r} does not match the shape {shape!r} in the name",
                ),
                (weight in WEIGHT_CLASSES, f"Weight {row.Weight!r} is not one of {', '.join(WEIGHT_CLASSES)}"),
                (
                    shape not in SHAPES or str(row.ID).strip() == str(SHAPES.index(shape)),
                    f"ID {row.ID!r} is not the shape index of {shape!r}",
                ),
                (
                    str(row.No).strip() == str(int(row.ID) + 1) if str(row.ID).strip().isdigit() else False,
                    f"No {row.No!r} is not ID + 1",
                ),
                (
                    weight not in WEIGHT_CLASSES or str(row.ID_W).strip() == str(WEIGHT_CLASSES.index(weight)),
                    f"ID_W {row.ID_W!r} does not match Weight {row.Weight!r}",
                ),
                (
                    n > len(NUMBER_WORDS) or str(row.Clothing).strip().lower() == f"{shape}_{NUMBER_WORDS[n - 1]}",
                    f"Clothing {row.Clothing!r} does not name garment {gid}",
                ),
            ]
            bad = [msg for ok, msg in checks if not ok]
            if bad:
                problems.append(
                    Problem(
                        where,
                        "; ".join(bad),
                        "correct the row so its labels agree",
                        "video",
                        _video_id(shape, n, int(m["k"])),
                    )
                )
                continue
            prev = labels.get(gid)
            if prev is not None and prev["weight_class"] != weight:
                problems.append(
                    Problem(
                        where,
                        f"garment {gid} has conflicting weight labels: {prev['weight_class']!r} in {prev['where']} and "
                        f"{weight!r} here",
                        "give every row of one garment the same Weight",
                        "garment",
                        gid,
                    )
                )
                continue
            labels.setdefault(gid, {"weight_class": weight, "grams": float("nan"), "where": where, "csv": csv.name})
    return labels, problems


def read_catalogue(path: Path, thresholds: tuple[float, float]) -> tuple[dict[str, dict], list[Problem]]:
    """A garment catalogue: rows with ``garment`` and ``grams`` and/or ``weight_class``."""
    if not path.exists():
        raise CaptureImportError(
            f"{path}: garment catalogue not found; pass an existing CSV with columns garment,grams or "
            "garment,weight_class"
        )
    table = read_csv_strict(path)
    table.columns = [str(c).strip().lower() for c in table.columns]
    if "garment" not in table.columns or not ({"grams", "weight_class"} & set(table.columns)):
        raise CaptureImportError(
            f"{path}: a catalogue needs a 'garment' column and 'grams' or 'weight_class'; found {list(table.columns)}"
        )
    labels, problems = {}, []
    for line_no, row in enumerate(table.to_dict("records"), start=2):
        gid = str(row["garment"]).strip()
        where = f"{path}:{line_no}"
        text = str(row.get("grams", "")).strip()
        try:
            grams = float(text) if text else float("nan")
        except ValueError:
            grams = -1.0
        if not (grams != grams or (np.isfinite(grams) and grams > 0)):
            raise CaptureImportError(f"{where}, column grams: {text!r} is not a weight in grams > 0; fix the row")
        wc = str(row.get("weight_class", "")).strip().lower() or None
        if wc is not None and wc not in WEIGHT_CLASSES:
            raise CaptureImportError(
                f"{where}, column weight_class: {wc!r} is not one of {', '.join(WEIGHT_CLASSES)}; fix the row"
            )
        if not re.fullmatch(r"[a-z]+_\d+", gid) or gid.split("_")[0] not in SHAPES:
            raise CaptureImportError(
                f"{where}, column garment: {gid!r} is not a garment id such as pant_1 (shapes: {', '.join(SHAPES)})"
            )
        if grams != grams and wc is None:
            raise CaptureImportError(f"{where}: garment {gid} has neither grams nor weight_class; give one of them")
        if grams == grams:
            from_grams = weight_class_from_grams(grams, thresholds)
            if wc is not None and wc != from_grams:
                problems.append(
                    Problem(
                        f"{path}:{line_no}",
                        f"garment {gid} weighs {grams:g} g, which is {from_grams!r} with thresholds {thresholds}, but "
                        f"is labelled {wc!r}",
                        "fix grams or weight_class, or the weight thresholds in params.yaml",
                        "garment",
                        gid,
                    )
                )
                continue
            wc = from_grams
        if gid in labels:  # the same row twice is harmless; two weights, even of one class, are a conflict
            first = labels[gid]
            if first["weight_class"] != wc or not (
                first["grams"] == grams or grams != grams and first["grams"] != first["grams"]
            ):
                problems.append(
                    Problem(
                        f"{path}:{line_no}",
                        f"garment {gid} has conflicting weight labels: {first['weight_class']!r} "
                        f"({first['grams']:g} g, {first['where']}) and {wc!r} ({grams:g} g) here",
                        "keep one row per garment",
                        "garment",
                        gid,
                    )
                )
            continue
        labels[gid] = {"weight_class": wc, "grams": grams, "where": f"{path}:{line_no}"}
    return labels, problems


# --------------------------------------------------------------------------- validation


def _check_frames(
    frames: pd.DataFrame, images: dict[str, dict], layout: str, expected_hw, depth_bits: str
) -> list[Problem]:
    """Per-frame checks: pairing, decoding, resolution, bit depth, empty depth."""
    problems = []
    fix_regen = "restore the file from the original capture, or set import.on_error: skip to leave this frame out"
    for (vid, frame), group in frames.groupby(["video_id", "frame"], sort=True):
        mods = group["modality"].tolist()
        for modality in ("depth", "rgb"):
            count = mods.count(modality)
            if count == 0:
                other = "rgb" if modality == "depth" else "depth"
                path = group.loc[group.modality == other, "path"].iloc[0]
                problems.append(
                    Problem(
                        path,
                        f"{other} frame {frame} of {vid} has no {modality} frame",
                        f"add the missing {modality} file or remove this one",
                        "frame",
                        vid,
                        frame,
                    )
                )
            elif count > 1:
                dup = group.loc[group.modality == modality, "path"].tolist()
                for path in dup:
                    others = ", ".join(d for d in dup if d != path)
                    problems.append(
                        Problem(
                            path,
                            f"duplicate {modality} frame {frame} of {vid} (also {others})",
                            "keep exactly one file per frame number",
                            "frame",
                            vid,
                            frame,
                        )
                    )
        for row in group.itertuples():
            info = images.get(row.path)
            if info is None:
                continue
            if not info["ok"]:
                problems.append(Problem(row.path, info["reason"], fix_regen, "frame", vid, frame))
                continue
            if row.modality == "mask":
                continue
            if (info["height"], info["width"]) != tuple(expected_hw):
                problems.append(
                    Problem(
                        row.path,
                        f"resolution {info['width']}x{info['height']} differs from the expected "
                        f"{expected_hw[1]}x{expected_hw[0]}",
                        "re-export the frame at the capture resolution"
                        if layout == "raw"
                        else "the release frames are 640x480; re-export this one",
                        "frame",
                        vid,
                        frame,
                    )
                )
                continue
            channels = _channel_problem(row.path, row.modality, info, vid, frame)
            if channels is not None:
                problems.append(channels)
                continue
            if row.modality == "depth":
                want16 = layout == "raw" or depth_bits == "16"
                if info["bits"] == 8 and want16:
                    problems.append(
                        Problem(
                            row.path,
                            "8-bit depth where 16-bit (uint16 millimetres) is expected",
                            "export depth as 16-bit PNG, or set import.release_depth_bits: auto for 8-bit release "
                            "files",
                            "frame",
                            vid,
                            frame,
                        )
                    )
                    continue
                if info["bits"] == 16 and depth_bits == "8":
                    problems.append(
                        Problem(
                            row.path,
                            "16-bit depth where 8-bit is expected",
                            "set import.release_depth_bits: auto or 16",
                            "frame",
                            vid,
                            frame,
                        )
                    )
                    continue
                if info["all_zero"]:
                    problems.append(
                        Problem(
                            row.path,
                            "depth frame is all zeros (no reading at all)",
                            "re-capture the frame or set import.on_error: skip",
                            "frame",
                            vid,
                            frame,
                        )
                    )
                    continue
    return problems


def _channel_problem(path: str, modality: str, info: dict, vid: str, frame: int) -> Problem | None:
    """A depth frame must hold one value per pixel (the same value in every channel will do: grey stored as
    colour), an RGB frame colour: else the problem."""
    if modality == "depth" and not info["grey"]:
        return Problem(
            path,
            f"depth frame has {info['channels']} different channels where depth is one value per pixel "
            "(millimetres); the segmentation would read only the first",
            "export depth as a single-channel (grayscale) PNG",
            "frame",
            vid,
            frame,
        )
    if modality == "rgb" and info["channels"] < 3:
        return Problem(
            path,
            "RGB frame is grayscale (1 channel): the segmentation finds the green background by its hue",
            "export the RGB frame in colour (3 channels)",
            "frame",
            vid,
            frame,
        )
    return None


def _unlisted_garments(rows: list[dict], labels: dict, catalogue: str) -> list[Problem]:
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


def _check_numbering(frames: pd.DataFrame, listed: set[tuple[str, int]] = frozenset()) -> list[Problem]:
    """Gaps in each video's frame numbers; frames already refused (``listed``: (video, frame)) are no gap."""
    problems = []
    for vid, group in frames[frames.modality == "depth"].groupby("video_id"):
        numbers = group["frame"].unique()
        numbers = np.union1d(numbers, [f for v, f in listed if v == vid and f < numbers.max()])
        expected = np.arange(1, numbers.max() + 1)
        missing = np.setdiff1d(expected, numbers)
        if len(missing):
            shown = ", ".join(str(x) for x in missing[:10]) + (" ..." if len(missing) > 10 else "")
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


def _left_out_with(frames: pd.DataFrame, kept: pd.DataFrame, problems: list[Problem]) -> list[Problem]:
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


def import_captures(
    source: str | os.PathLike,
    out: str | os.PathLike,
    on_error: str = "fail",
    min_frames: int = 4,
    catalogue: str | os.PathLike | None = None,
    weight_thresholds_g: tuple[float, float] = (180.0, 300.0),
    release_depth_bits: str = "auto",
    workers: int | None = None,
    progress: bool = True,
    max_image_pixels: int = MAX_IMAGE_PIXELS,
) -> ImportResult:
    """Validate the captures in ``source`` and write manifest.csv, videos.csv and import_summary.json to ``out``.

    ``source`` is only read. ``out`` is written as a whole: into a temporary sibling folder renamed into place
    at the end, so a killed import leaves the previous complete output (or none), never a mix."""
    if on_error not in ("fail", "skip"):
        raise CaptureImportError(f"import.on_error must be 'fail' or 'skip', got {on_error!r}")
    if str(release_depth_bits) not in ("auto", "8", "16"):
        raise CaptureImportError(f"import.release_depth_bits must be auto, 8 or 16, got {release_depth_bits!r}")
    release_depth_bits = str(release_depth_bits)
    if not (isinstance(max_image_pixels, int) and max_image_pixels > 0):
        raise CaptureImportError(f"import.max_image_pixels must be a whole number > 0, got {max_image_pixels!r}")
    light_max, heavy_min = (float(t) for t in weight_thresholds_g)
    if not 0 < light_max <= heavy_min:
        raise CaptureImportError(
            f"weight thresholds must satisfy 0 < light_max_g <= heavy_min_g, got {light_max:g} and {heavy_min:g} "
            "(params.yaml import.light_max_g / import.heavy_min_g)"
        )
    source, out = Path(source), Path(out)
    check_path_text(source, "source")
    check_path_text(out, "--out")
    layout = detect_layout(source)
    _check_out(source, out)
    workers = workers or os.cpu_count() or 1

    labels: dict[str, dict] = {}
    if layout == "raw":
        rows, problems, session = _scan_raw(source)
        expected_hw = (int(session.get("height", 480)), int(session.get("width", 640)))
        fps = float(session.get("fps", 30.0))
        cat_path = Path(catalogue) if catalogue else source / "catalogue.csv"
        if catalogue and not cat_path.is_file():
            raise CaptureImportError(
                f"{cat_path}: garment catalogue not found (--catalogue / import.catalogue); give an existing CSV "
                "with columns garment,grams or garment,weight_class, "
                "or leave it empty to use the source's catalogue.csv"
            )
        if cat_path.exists():
            labels, cat_problems = read_catalogue(cat_path, weight_thresholds_g)
            problems += cat_problems
        label_source = str(cat_path) if cat_path.exists() else "none"
    else:
        rows, problems, csvs = _scan_release(source)
        expected_hw, fps = RELEASE_RESOLUTION, RELEASE_FPS
        labels, csv_problems = read_release_csvs(csvs)
        problems += csv_problems
        label_source = ", ".join(sorted({str(c) for c in csvs})) if labels else "file names"
        if not labels and catalogue:
            labels, cat_problems = read_catalogue(Path(catalogue), weight_thresholds_g)
            problems += cat_problems
            label_source = str(catalogue)
    if not rows:
        raise CaptureImportError(
            f"{source}: the capture folder holds no frames; add captures or generate them with 'cpdyn synth --out "
            f"{source}'"
        )
    if labels and label_source in (str(catalogue), str(source / "catalogue.csv")):  # a catalogue lists every garment
        problems += _unlisted_garments(rows, labels, label_source)

    frames = pd.DataFrame(rows)
    images = _inspect_all(frames.loc[frames.modality != "mask", "path"].tolist(), workers, progress, max_image_pixels)
    problems += _check_frames(frames, images, layout, expected_hw, release_depth_bits)
    problems += _check_numbering(frames, {(p.video_id, p.frame) for p in problems if p.scope == "frame"})

    # depth bit depth must agree across the whole dataset (release files may be 8 or 16 bit)
    flagged = {p.path for p in problems}
    depth_paths = [p for p in frames.loc[frames.modality == "depth", "path"] if p not in flagged and images[p]["ok"]]
    bits_seen = sorted({images[p]["bits"] for p in depth_paths})
    if len(bits_seen) > 1:
        problems.append(
            Problem(
                str(source),
                f"depth files mix {bits_seen[0]}-bit and {bits_seen[1]}-bit PNGs",
                "export all depth frames with one bit depth",
                "dataset",
            )
        )

    # ----- decide what is dropped
    bad_frames = {(p.video_id, p.frame) for p in problems if p.scope == "frame"}
    gap_start = {p.video_id: p.frame for p in problems if p.scope == "gap"}
    bad_videos = {p.video_id for p in problems if p.scope == "video"}
    bad_garments = {p.video_id for p in problems if p.scope == "garment"}
    dataset_problems = [p for p in problems if p.scope == "dataset"]

    pairs = (
        frames[frames.modality.isin(["depth", "rgb"])]
        .pivot_table(
            index=["video_id", "shape", "number", "drop", "frame"], columns="modality", values="path", aggfunc="first"
        )
        .reset_index()
    )
    masks = frames[frames.modality == "mask"].set_index(["video_id", "frame"])["path"]
    pairs = pairs.dropna(subset=["depth", "rgb"])
    pairs["garment"] = pairs["shape"] + "_" + pairs["number"].astype(str)
    keep = ~pairs.apply(
        lambda r: (r.video_id, r.frame) in bad_frames or r.video_id in bad_videos or r.garment in bad_garments, axis=1
    )
    keep &= ~pairs.apply(lambda r: r.video_id in gap_start and r.frame >= gap_start[r.video_id], axis=1)
    pairs = pairs[keep]
    # after dropping frames: which videos are still long enough, and which garments have labels
    lengths = pairs.groupby("video_id")["frame"].count()
    short = lengths[lengths < min_frames]
    for vid, n in short.items():
        folder = str(Path(pairs.loc[pairs.video_id == vid, "depth"].iloc[0]).parent)
        problems.append(
            Problem(
                folder,
                f"video {vid} has {n} usable frame(s), fewer than the {min_frames} an LSTM window needs",
                "capture a longer video, or lower import.min_frames",
                "video",
                vid,
            )
        )
    pairs = pairs[~pairs.video_id.isin(short.index)]
    if on_error == "skip":
        problems += _left_out_with(frames, pairs, problems)
    missing_label_garments = sorted(set(pairs.garment) - set(labels))

    if problems and on_error == "fail":
        lines = "\n  ".join(p.line() for p in problems[:50])
        more = f"\n  ... and {len(problems) - 50} more" if len(problems) > 50 else ""
        raise CaptureImportError(
            f"{len(problems)} problem(s) in {source}:\n  {lines}{more}\nFix them, or set import.on_error: skip (cpdyn "
            "import --on-error skip) to leave the affected frames out."
        )
    if dataset_problems and on_error == "skip":
        lines = "\n  ".join(p.line() for p in dataset_problems)
        raise CaptureImportError(f"problems that skipping cannot fix in {source}:\n  {lines}")
    if pairs.empty:
        raise CaptureImportError(
            f"{source}: no usable frames remain after validation; see the problems listed in "
            f"{out / 'import_summary.json'}"
        )

    # ----- manifest
    info_by_path = {p: images[p] for p in pairs["depth"]}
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
                "timestamp_s": np.round((pairs["frame"].values - 1) / fps, 6),
                "phase": ground_truth_phases(pairs, layout),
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
    manifest.insert(0, "layout", layout)

    videos = (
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
    skipped = [asdict(p) for p in problems]
    summary = {
        "layout": layout,
        "source": str(source),
        "out": str(out),
        "label_source": label_source,
        "frames": int(len(manifest)),
        "videos": int(len(videos)),
        "garments": int(manifest["garment"].nunique()),
        "fps": fps,
        "resolution": f"{expected_hw[1]}x{expected_hw[0]}",
        "depth_bits": bits_seen,
        "on_error": on_error,
        "skipped_count": len(skipped),
        "skipped": skipped,
        "garments_without_weight": missing_label_garments,
        "videos_per_shape": {s: int((videos["shape"] == s).sum()) for s in SHAPES},
        "videos_per_weight_class": {
            w: int((videos["weight_class"] == w).sum())
            for w in (*WEIGHT_CLASSES, "unknown")
            if (videos["weight_class"] == w).any()
        },
    }
    with atomic_dir(out) as tmp:
        write_csv(tmp / "manifest.csv", manifest)
        write_csv(tmp / "videos.csv", videos)
        write_json(tmp / "import_summary.json", summary)
    return ImportResult(layout, manifest, videos, problems, summary)


def ground_truth_phases(pairs: pd.DataFrame, layout: str) -> list[str]:
    """Each frame's phase of the drop (``cpdyn.synth.fall.drop_phases``: approach, lift, hold, fall,
    settled) from the simulator's ``frames.csv`` beside a raw drop's ``rgb/`` folder; "" where there
    is none (the published release, or captures without ground truth)."""
    from cpdyn.synth.fall import drop_phases

    phases = [""] * len(pairs)
    if layout != "raw" or pairs.empty:
        return phases
    drop_dirs = pairs["rgb"].map(lambda p: str(Path(p).parent.parent))
    for folder, idx in pairs.groupby(drop_dirs.values).indices.items():
        path = Path(folder) / "frames.csv"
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


def _check_out(source: Path, out: Path) -> None:
    """``out`` may not be the source or inside it, nor a file, nor a folder of other files (it is replaced whole)."""
    src, dst = source.resolve(), out.resolve()
    if dst == src or dst.is_relative_to(src):
        raise CaptureImportError(
            f"--out {out} is inside the source {source}: the source is never written to; "
            "choose an output folder outside it (e.g. build/import)"
        )
    if out.exists() and not out.is_dir():
        raise CaptureImportError(f"--out {out} is a file; give a folder for the manifest (e.g. build/import)")
    if out.is_dir():
        others = sorted(p.name for p in out.iterdir() if p.name not in IMPORT_OUTPUTS)
        if others:
            shown = ", ".join(others[:5]) + (" ..." if len(others) > 5 else "")
            raise CaptureImportError(
                f"--out {out} holds other files ({shown}); the import replaces the whole folder, "
                "so give an empty or new folder (e.g. build/import)"
            )
