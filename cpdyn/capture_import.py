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

import json
import os
import re
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
from tqdm.auto import tqdm

from cpdyn.atomic import write_csv, write_json
from cpdyn.errors import CpdynError
from cpdyn.labels import NUMBER_WORDS, SHAPES, WEIGHT_CLASSES, weight_class_from_grams

RELEASE_NAME = re.compile(r"^(?P<shape>[A-Za-z]+)_(?P<n>\d+)_move(?P<k>\d+)_(?P<frame>\d+)_(?P<modality>depth|rgb)_masked\.png$")
RELEASE_CSV_HEADER = ["Name", "Clothing", "Category", "Weight", "ID", "No", "ID_W"]
RAW_FRAME = re.compile(r"^(?P<frame>\d+)\.(?P<ext>png|jpg|jpeg)$", re.IGNORECASE)
RELEASE_RESOLUTION = (480, 640)  # height, width
RELEASE_FPS = 30.0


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

    def describe(self) -> str:
        s = self.summary
        text = f"imported {s['frames']} frames in {s['videos']} videos ({self.layout} layout) -> {s['out']}"
        if self.problems:
            text += f"; skipped {len(self.problems)} problem(s), listed in {s['out']}/import_summary.json"
        return text


# --------------------------------------------------------------------------- images


def inspect_image(path: str) -> dict:
    """Decode one image file and report what it is; never raises."""
    info = {"path": path, "ok": False, "reason": "", "height": 0, "width": 0, "bits": 0, "channels": 0, "all_zero": False}
    try:
        with open(path, "rb") as fh:
            data = fh.read()
    except OSError as exc:
        info["reason"] = f"cannot be read ({exc.strerror})"
        return info
    lower = path.lower()
    if lower.endswith(".png") and (not data.startswith(b"\x89PNG\r\n\x1a\n") or b"IEND" not in data[-12:]):
        info["reason"] = "is a truncated or corrupt PNG (no PNG signature or no IEND chunk at the end)"
        return info
    if lower.endswith((".jpg", ".jpeg")) and (not data.startswith(b"\xff\xd8") or not data.rstrip(b"\x00").endswith(b"\xff\xd9")):
        info["reason"] = "is a truncated or corrupt JPEG (missing start or end marker)"
        return info
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None:
        info["reason"] = "cannot be decoded as an image (corrupt file)"
        return info
    info.update(
        ok=True,
        height=int(img.shape[0]),
        width=int(img.shape[1]),
        bits=int(img.dtype.itemsize * 8),
        channels=1 if img.ndim == 2 else int(img.shape[2]),
        all_zero=not bool(img.any()),
    )
    return info


def _inspect_all(paths: list[str], workers: int, progress: bool) -> dict[str, dict]:
    if workers <= 1 or len(paths) < 64:
        return {p: inspect_image(p) for p in tqdm(paths, desc="import: check images", unit="img", disable=not progress)}
    with ProcessPoolExecutor(max_workers=workers) as pool:
        it = pool.map(inspect_image, paths, chunksize=64)
        return {p: r for p, r in zip(paths, tqdm(it, total=len(paths), desc="import: check images", unit="img", disable=not progress), strict=True)}


# --------------------------------------------------------------------------- layouts


def detect_layout(source: Path) -> str:
    if not source.exists():
        raise CaptureImportError(f"{source}: the capture folder does not exist; check import.source in params.yaml or the SOURCE argument")
    if not source.is_dir():
        raise CaptureImportError(f"{source}: is a file, not a capture folder; point the import at the folder that holds the captures")
    if (source / "session.json").exists() or any(source.glob("*_*/move*/depth")):
        return "raw"
    for _root, _dirs, files in os.walk(source):
        if any(RELEASE_NAME.match(f) for f in files):
            return "release"
    raise CaptureImportError(
        f"{source}: no captures found (the folder is empty or holds neither cpdyn raw sessions "
        f"'{{shape}}_{{n}}/move{{k}}/depth/001.png' nor release files '{{shape}}_{{n}}_move{{k}}_001_depth_masked.png'); "
        f"generate a sample with 'cpdyn synth --out {source}' or point the import at your dataset"
    )


def _video_id(shape: str, n: int, k: int) -> str:
    return f"{shape}_{n}_move{k}"


def _scan_raw(source: Path) -> tuple[list[dict], list[Problem], dict]:
    """Rows of (video, frame, modality, path) for the raw layout, plus problems and session info."""
    session = {}
    if (source / "session.json").exists():
        try:
            session = json.loads((source / "session.json").read_text())
        except json.JSONDecodeError as exc:
            raise CaptureImportError(f"{source / 'session.json'}: is not valid JSON ({exc}); restore it or regenerate the captures") from exc
    rows, problems = [], []
    garment_dir = re.compile(r"^(?P<shape>[A-Za-z]+)_(?P<n>\d+)$")
    for gdir in sorted(p for p in source.iterdir() if p.is_dir() and not p.name.startswith(".")):
        m = garment_dir.match(gdir.name)
        if not m:
            continue
        shape, n = m["shape"].lower(), int(m["n"])
        for mdir in sorted(p for p in gdir.iterdir() if p.is_dir() and re.fullmatch(r"move\d+", p.name)):
            k = int(mdir.name[4:])
            vid = _video_id(shape, n, k)
            if shape not in SHAPES:
                problems.append(Problem(str(mdir), f"unknown shape name {shape!r}", f"rename the folder to one of {', '.join(SHAPES)}", "video", vid))
            for modality in ("rgb", "depth", "mask"):
                mod_dir = mdir / modality
                if not mod_dir.is_dir():
                    continue
                for f in sorted(mod_dir.iterdir()):
                    fm = RAW_FRAME.match(f.name)
                    if fm:
                        rows.append(dict(video_id=vid, shape=shape, number=n, drop=k, frame=int(fm["frame"]), modality=modality, path=str(f)))
    return rows, problems, session


def _scan_release(source: Path) -> tuple[list[dict], list[Problem], list[Path]]:
    rows, problems, csvs = [], [], []
    for root, dirs, files in os.walk(source):
        dirs[:] = sorted(d for d in dirs if not d.startswith("."))
        for f in sorted(files):
            path = Path(root) / f
            if f.lower().endswith(".csv"):
                csvs.append(path)
                continue
            m = RELEASE_NAME.match(f)
            if not m:
                continue
            shape, n, k = m["shape"].lower(), int(m["n"]), int(m["k"])
            vid = _video_id(shape, n, k)
            if shape not in SHAPES:
                problems.append(Problem(str(path), f"unknown shape name {m['shape']!r} in the file name", f"rename it to one of {', '.join(SHAPES)}", "video", vid))
            rows.append(dict(video_id=vid, shape=shape, number=n, drop=k, frame=int(m["frame"]), modality=m["modality"], path=str(path)))
    return rows, problems, csvs


def read_release_csvs(csvs: list[Path]) -> tuple[dict[str, dict], list[Problem]]:
    """Labels per garment id (``pant_1``) from the release's split CSVs; conflicts are problems."""
    labels: dict[str, dict] = {}
    problems: list[Problem] = []
    for csv in csvs:
        with open(csv, newline="") as fh:
            header = fh.readline().strip().split(",")
        if header != RELEASE_CSV_HEADER:
            continue  # some other CSV (not a release split file)
        table = pd.read_csv(csv, dtype=str)
        for line_no, row in enumerate(table.itertuples(index=False), start=2):
            m = RELEASE_NAME.match(str(row.Name))
            where = f"{csv}:{line_no}"
            if not m:
                problems.append(Problem(where, f"Name {row.Name!r} is not a release frame name", "fix the row or remove it", "dataset"))
                continue
            shape, n = m["shape"].lower(), int(m["n"])
            gid = f"{shape}_{n}"
            weight = str(row.Weight).strip().lower()
            checks = [
                (str(row.Category).strip().lower() == shape, f"Category {row.Category!r} does not match the shape {shape!r} in the name"),
                (weight in WEIGHT_CLASSES, f"Weight {row.Weight!r} is not one of {', '.join(WEIGHT_CLASSES)}"),
                (shape not in SHAPES or str(row.ID).strip() == str(SHAPES.index(shape)), f"ID {row.ID!r} is not the shape index of {shape!r}"),
                (str(row.No).strip() == str(int(row.ID) + 1) if str(row.ID).strip().isdigit() else False, f"No {row.No!r} is not ID + 1"),
                (weight not in WEIGHT_CLASSES or str(row.ID_W).strip() == str(WEIGHT_CLASSES.index(weight)), f"ID_W {row.ID_W!r} does not match Weight {row.Weight!r}"),
                (n > len(NUMBER_WORDS) or str(row.Clothing).strip().lower() == f"{shape}_{NUMBER_WORDS[n - 1]}", f"Clothing {row.Clothing!r} does not name garment {gid}"),
            ]
            bad = [msg for ok, msg in checks if not ok]
            if bad:
                problems.append(Problem(where, "; ".join(bad), "correct the row so its labels agree", "video", _video_id(shape, n, int(m["k"]))))
                continue
            prev = labels.get(gid)
            if prev is not None and prev["weight_class"] != weight:
                problems.append(
                    Problem(where, f"garment {gid} has conflicting weight labels: {prev['weight_class']!r} in {prev['where']} and {weight!r} here",
                            "give every row of one garment the same Weight", "garment", gid)
                )
                continue
            labels.setdefault(gid, {"weight_class": weight, "grams": float("nan"), "where": where, "csv": csv.name})
    return labels, problems


def read_catalogue(path: Path, thresholds: tuple[float, float]) -> tuple[dict[str, dict], list[Problem]]:
    """A garment catalogue: rows with ``garment`` and ``grams`` and/or ``weight_class``."""
    if not path.exists():
        raise CaptureImportError(f"{path}: garment catalogue not found; pass an existing CSV with columns garment,grams or garment,weight_class")
    table = pd.read_csv(path)
    if "garment" not in table.columns or not ({"grams", "weight_class"} & set(table.columns)):
        raise CaptureImportError(f"{path}: a catalogue needs a 'garment' column and 'grams' or 'weight_class'; found {list(table.columns)}")
    labels, problems = {}, []
    for line_no, row in enumerate(table.to_dict("records"), start=2):
        gid = str(row["garment"])
        grams = float(row["grams"]) if "grams" in row and pd.notna(row.get("grams")) else float("nan")
        wc = str(row["weight_class"]).lower() if pd.notna(row.get("weight_class")) else None
        if grams == grams:
            from_grams = weight_class_from_grams(grams, thresholds)
            if wc is not None and wc != from_grams:
                problems.append(Problem(f"{path}:{line_no}", f"garment {gid} weighs {grams:g} g, which is {from_grams!r} with thresholds {thresholds}, but is labelled {wc!r}",
                                        "fix grams or weight_class, or the weight thresholds in params.yaml", "garment", gid))
                continue
            wc = from_grams
        if gid in labels and labels[gid]["weight_class"] != wc:
            problems.append(Problem(f"{path}:{line_no}", f"garment {gid} has conflicting weight labels: {labels[gid]['weight_class']!r} and {wc!r}",
                                    "keep one row per garment", "garment", gid))
            continue
        labels[gid] = {"weight_class": wc, "grams": grams, "where": f"{path}:{line_no}"}
    return labels, problems


# --------------------------------------------------------------------------- validation


def _check_frames(frames: pd.DataFrame, images: dict[str, dict], layout: str, expected_hw, depth_bits: str) -> list[Problem]:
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
                problems.append(Problem(path, f"{other} frame {frame} of {vid} has no {modality} frame", f"add the missing {modality} file or remove this one", "frame", vid, frame))
            elif count > 1:
                dup = group.loc[group.modality == modality, "path"].tolist()
                for path in dup:
                    others = ", ".join(d for d in dup if d != path)
                    problems.append(Problem(path, f"duplicate {modality} frame {frame} of {vid} (also {others})", "keep exactly one file per frame number", "frame", vid, frame))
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
                problems.append(Problem(row.path, f"resolution {info['width']}x{info['height']} differs from the expected {expected_hw[1]}x{expected_hw[0]}",
                                        "re-export the frame at the capture resolution" if layout == "raw" else "the release frames are 640x480; re-export this one", "frame", vid, frame))
                continue
            if row.modality == "depth":
                want16 = layout == "raw" or depth_bits == "16"
                if info["bits"] == 8 and want16:
                    problems.append(Problem(row.path, "8-bit depth where 16-bit (uint16 millimetres) is expected",
                                            "export depth as 16-bit PNG, or set import.release_depth_bits: auto for 8-bit release files", "frame", vid, frame))
                    continue
                if info["bits"] == 16 and depth_bits == "8":
                    problems.append(Problem(row.path, "16-bit depth where 8-bit is expected", "set import.release_depth_bits: auto or 16", "frame", vid, frame))
                    continue
                if info["all_zero"]:
                    problems.append(Problem(row.path, "depth frame is all zeros (no reading at all)", "re-capture the frame or set import.on_error: skip", "frame", vid, frame))
                    continue
    return problems


def _check_numbering(frames: pd.DataFrame) -> list[Problem]:
    problems = []
    for vid, group in frames[frames.modality == "depth"].groupby("video_id"):
        numbers = np.sort(group["frame"].unique())
        expected = np.arange(1, numbers.max() + 1)
        missing = np.setdiff1d(expected, numbers)
        if len(missing):
            shown = ", ".join(str(x) for x in missing[:10]) + (" ..." if len(missing) > 10 else "")
            folder = str(Path(group["path"].iloc[0]).parent)
            problems.append(Problem(folder, f"video {vid} has a gap in its frame numbering: frame(s) {shown} missing",
                                    "restore the missing frames, or set import.on_error: skip to keep only the frames before the gap", "gap", vid, int(missing[0])))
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
        garment = f"{row.shape}_{row.number}"
        why = first_reason.get((row.video_id, row.frame)) or first_reason.get((row.video_id, None)) or first_reason.get((garment, None), "")
        out.append(Problem(row.path, f"left out with frame {row.frame} of {row.video_id}: {why}", "see the problem listed for that frame or video", "companion", row.video_id, row.frame))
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
) -> ImportResult:
    """Validate the captures in ``source`` and write manifest.csv, videos.csv and import_summary.json to ``out``."""
    if on_error not in ("fail", "skip"):
        raise CaptureImportError(f"import.on_error must be 'fail' or 'skip', got {on_error!r}")
    if str(release_depth_bits) not in ("auto", "8", "16"):
        raise CaptureImportError(f"import.release_depth_bits must be auto, 8 or 16, got {release_depth_bits!r}")
    release_depth_bits = str(release_depth_bits)
    source, out = Path(source), Path(out)
    layout = detect_layout(source)
    workers = workers or os.cpu_count() or 1

    labels: dict[str, dict] = {}
    if layout == "raw":
        rows, problems, session = _scan_raw(source)
        expected_hw = (int(session.get("height", 480)), int(session.get("width", 640)))
        fps = float(session.get("fps", 30.0))
        cat_path = Path(catalogue) if catalogue else source / "catalogue.csv"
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
        raise CaptureImportError(f"{source}: the capture folder holds no frames; add captures or generate them with 'cpdyn synth --out {source}'")

    frames = pd.DataFrame(rows)
    images = _inspect_all(frames.loc[frames.modality != "mask", "path"].tolist(), workers, progress)
    problems += _check_frames(frames, images, layout, expected_hw, release_depth_bits)
    problems += _check_numbering(frames)

    # depth bit depth must agree across the whole dataset (release files may be 8 or 16 bit)
    flagged = {p.path for p in problems}
    depth_paths = [p for p in frames.loc[frames.modality == "depth", "path"] if p not in flagged and images[p]["ok"]]
    bits_seen = sorted({images[p]["bits"] for p in depth_paths})
    if len(bits_seen) > 1:
        problems.append(Problem(str(source), f"depth files mix {bits_seen[0]}-bit and {bits_seen[1]}-bit PNGs", "export all depth frames with one bit depth", "dataset"))

    # ----- decide what is dropped
    bad_frames = {(p.video_id, p.frame) for p in problems if p.scope == "frame"}
    gap_start = {p.video_id: p.frame for p in problems if p.scope == "gap"}
    bad_videos = {p.video_id for p in problems if p.scope == "video"}
    bad_garments = {p.video_id for p in problems if p.scope == "garment"}
    dataset_problems = [p for p in problems if p.scope == "dataset"]

    pairs = frames[frames.modality.isin(["depth", "rgb"])].pivot_table(index=["video_id", "shape", "number", "drop", "frame"], columns="modality", values="path", aggfunc="first").reset_index()
    masks = frames[frames.modality == "mask"].set_index(["video_id", "frame"])["path"]
    pairs = pairs.dropna(subset=["depth", "rgb"])
    pairs["garment"] = pairs["shape"] + "_" + pairs["number"].astype(str)
    keep = ~pairs.apply(lambda r: (r.video_id, r.frame) in bad_frames or r.video_id in bad_videos or r.garment in bad_garments, axis=1)
    keep &= ~pairs.apply(lambda r: r.video_id in gap_start and r.frame >= gap_start[r.video_id], axis=1)
    pairs = pairs[keep]
    # after dropping frames: which videos are still long enough, and which garments have labels
    lengths = pairs.groupby("video_id")["frame"].count()
    short = lengths[lengths < min_frames]
    for vid, n in short.items():
        folder = str(Path(pairs.loc[pairs.video_id == vid, "depth"].iloc[0]).parent)
        problems.append(Problem(folder, f"video {vid} has {n} usable frame(s), fewer than the {min_frames} an LSTM window needs",
                                "capture a longer video, or lower import.min_frames", "video", vid))
    pairs = pairs[~pairs.video_id.isin(short.index)]
    if on_error == "skip":
        problems += _left_out_with(frames, pairs, problems)
    missing_label_garments = sorted(set(pairs.garment) - set(labels))

    if problems and on_error == "fail":
        lines = "\n  ".join(p.line() for p in problems[:50])
        more = f"\n  ... and {len(problems) - 50} more" if len(problems) > 50 else ""
        raise CaptureImportError(f"{len(problems)} problem(s) in {source}:\n  {lines}{more}\nFix them, or set import.on_error: skip (cpdyn import --on-error skip) to leave the affected frames out.")
    if dataset_problems and on_error == "skip":
        lines = "\n  ".join(p.line() for p in dataset_problems)
        raise CaptureImportError(f"problems that skipping cannot fix in {source}:\n  {lines}")
    if pairs.empty:
        raise CaptureImportError(f"{source}: no usable frames remain after validation; see the problems listed in {out / 'import_summary.json'}")

    # ----- manifest
    info_by_path = {p: images[p] for p in pairs["depth"]}
    manifest = pd.DataFrame(
        {
            "video_id": pairs["video_id"].values,
            "garment": pairs["garment"].values,
            "shape": pairs["shape"].values,
            "weight_class": [labels.get(g, {}).get("weight_class", "unknown") for g in pairs["garment"]],
            "grams": [labels.get(g, {}).get("grams", float("nan")) for g in pairs["garment"]],
            "drop": pairs["drop"].values,
            "frame": pairs["frame"].values,
            "timestamp_s": np.round((pairs["frame"].values - 1) / fps, 6),
            "rgb_path": pairs["rgb"].values,
            "depth_path": pairs["depth"].values,
            "mask_path": [masks.get((v, f), "") for v, f in zip(pairs["video_id"], pairs["frame"], strict=True)],
            "depth_bits": [info_by_path[p]["bits"] for p in pairs["depth"]],
            "width": [info_by_path[p]["width"] for p in pairs["depth"]],
            "height": [info_by_path[p]["height"] for p in pairs["depth"]],
        }
    ).sort_values(["shape", "garment", "drop", "frame"], key=lambda c: c.map(SHAPES.index) if c.name == "shape" else c).reset_index(drop=True)
    manifest.insert(0, "layout", layout)

    videos = (
        manifest.groupby(["video_id", "garment", "shape", "weight_class", "drop"], sort=False)
        .agg(grams=("grams", "first"), frames=("frame", "count"), first_frame=("frame", "min"), last_frame=("frame", "max"),
             duration_s=("timestamp_s", lambda t: round(float(t.max() - t.min()), 4)), depth_bits=("depth_bits", "first"))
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
        "videos_per_weight_class": {w: int((videos["weight_class"] == w).sum()) for w in (*WEIGHT_CLASSES, "unknown") if (videos["weight_class"] == w).any()},
    }
    out.mkdir(parents=True, exist_ok=True)
    write_csv(out / "manifest.csv", manifest)
    write_csv(out / "videos.csv", videos)
    write_json(out / "import_summary.json", summary)
    return ImportResult(layout, manifest, videos, problems, summary)
