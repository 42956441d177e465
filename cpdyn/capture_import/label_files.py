"""The label files: the release's split CSVs and the garment catalogue (``catalogue.csv``).

``read_catalogue_table`` is the one reader of a catalogue file: the import's weight labels
(``read_catalogue``), the drops a session declares (``catalogue_garments``), the fall figures'
weights (``catalogue_weights``) and the generator's garment specs (``cpdyn.synth.garments``) all
read it through it.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pandas as pd

from cpdyn import tables
from cpdyn.capture_import.layouts import RELEASE_NAME, video_id
from cpdyn.capture_import.problems import CaptureImportError, Problem
from cpdyn.errors import CpdynError
from cpdyn.labels import NUMBER_WORDS, SHAPES, WEIGHT_CLASSES, garment_id, weight_class_from_grams

RELEASE_CSV_HEADER = ["Name", "Clothing", "Category", "Weight", "ID", "No", "ID_W"]


def read_csv_strict(path: Path) -> pd.DataFrame:
    """``cpdyn.tables.read_csv_strict``, its errors ``CaptureImportError``s."""
    return tables.read_csv_strict(path, CaptureImportError)


def read_catalogue_table(path: str | Path, error: type[CpdynError] = CaptureImportError) -> pd.DataFrame:
    """A garment catalogue as strings, its header names stripped and lower-cased (``tables.read_csv_strict``:
    UTF-8, a BOM and any newline accepted, every row as many fields as the header, no column twice); rows
    whose cells are all empty are dropped. A missing file is an ``error`` naming it."""
    path = Path(path)
    if not path.is_file():
        raise error(
            f"{path}: garment catalogue not found; give an existing CSV (the catalogue.csv that 'cpdyn synth' "
            "writes, or one with columns garment,grams or garment,weight_class)"
        )
    table = tables.read_csv_strict(path, error)
    table.columns = [str(c).strip().lower() for c in table.columns]
    blank = table.apply(lambda row: not any(str(c).strip() for c in row), axis=1) if len(table) else []
    return table[~np.asarray(blank, bool)] if len(table) else table


def catalogue_garments(path: Path) -> list[str]:
    """The garment ids a catalogue lists (its ``garment`` column), [] for a catalogue that cannot be read:
    ``read_catalogue`` reports what is wrong with it."""
    try:
        table = read_catalogue_table(path)
    except CaptureImportError:
        return []
    return table["garment"].str.strip().tolist() if "garment" in table.columns else []


def catalogue_weights(path: Path) -> dict[str, tuple[str, float]]:
    """garment -> (weight class, grams) as a catalogue states them ({} without a file or a ``garment``
    column; a column it lacks reads as unknown). For figures: the import's labels are the checked ones."""
    if not Path(path).is_file():
        return {}
    table = read_catalogue_table(path)
    if "garment" not in table.columns:
        return {}
    classes = table["weight_class"] if "weight_class" in table.columns else ["unknown"] * len(table)
    grams = pd.to_numeric(table["grams"], errors="coerce") if "grams" in table.columns else [np.nan] * len(table)
    return {g.strip(): (w or "unknown", float(m)) for g, w, m in zip(table["garment"], classes, grams, strict=True)}


# --------------------------------------------------------------------------- the release's split CSVs


def read_release_csvs(csvs: list[Path]) -> tuple[dict[str, dict], list[Problem]]:
    """Labels per garment id (``pant_1``) from the release's split CSVs; conflicts are problems."""
    labels: dict[str, dict] = {}
    problems: list[Problem] = []
    for csv in csvs:
        table, problem = _release_table(csv)
        if problem is not None:
            problems.append(problem)
        if table is None:
            continue
        for line_no, row in enumerate(table.itertuples(index=False), start=2):
            where = f"{csv}:{line_no}"
            m = RELEASE_NAME.match(str(row.Name))
            if not m:
                problems.append(
                    Problem(
                        where, f"Name {row.Name!r} is not a release frame name", "fix the row or remove it", "dataset"
                    )
                )
                continue
            problem = _release_row_problem(row, m, where) or _weight_conflict(labels, row, m, where)
            if problem is not None:
                problems.append(problem)
                continue
            gid = garment_id(m["shape"].lower(), int(m["n"]))
            weight = str(row.Weight).strip().lower()
            labels.setdefault(gid, {"weight_class": weight, "grams": float("nan"), "where": where, "csv": csv.name})
    return labels, problems


def _release_table(csv: Path) -> tuple[pd.DataFrame | None, Problem | None]:
    """A release split CSV's rows (None for some other CSV, or one that cannot be read) and its problem."""
    wanted = [h.lower() for h in RELEASE_CSV_HEADER]
    try:
        with open(csv, newline="", encoding="utf-8-sig") as fh:
            header = [h.strip().lower() for h in fh.readline().strip().split(",")]
    except UnicodeDecodeError as exc:
        reason = f"is not UTF-8 text ({exc.reason} at byte {exc.start})"
        return None, Problem(str(csv), reason, "save the CSV as UTF-8", "dataset")
    if header != wanted:
        if {"name", "weight"} <= set(header):  # meant as a split file: a wrong header must not drop its labels
            reason = f"line 1: header {','.join(header)} is not the release split header {','.join(RELEASE_CSV_HEADER)}"
            return None, Problem(str(csv), reason, "give the file exactly these columns, in this order", "dataset")
        return None, None  # some other CSV (not a release split file)
    try:
        table = read_csv_strict(csv)
    except CaptureImportError as exc:
        return None, Problem(str(csv), f"cannot be read as CSV: {exc}", "fix the file's rows", "dataset")
    table.columns = RELEASE_CSV_HEADER
    return table, None


def _release_row_problem(row, m: re.Match, where: str) -> Problem | None:
    """The labels of one split-CSV row that disagree with each other or with the frame name it gives."""
    shape, n = m["shape"].lower(), int(m["n"])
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
            f"Clothing {row.Clothing!r} does not name garment {garment_id(shape, n)}",
        ),
    ]
    bad = [msg for ok, msg in checks if not ok]
    if not bad:
        return None
    return Problem(
        where, "; ".join(bad), "correct the row so its labels agree", "video", video_id(shape, n, int(m["k"]))
    )


def _weight_conflict(labels: dict, row, m: re.Match, where: str) -> Problem | None:
    gid = garment_id(m["shape"].lower(), int(m["n"]))
    weight = str(row.Weight).strip().lower()
    prev = labels.get(gid)
    if prev is None or prev["weight_class"] == weight:
        return None
    return Problem(
        where,
        f"garment {gid} has conflicting weight labels: {prev['weight_class']!r} in {prev['where']} and {weight!r} here",
        "give every row of one garment the same Weight",
        "garment",
        gid,
    )


# --------------------------------------------------------------------------- the garment catalogue


def read_catalogue(path: Path, thresholds: tuple[float, float]) -> tuple[dict[str, dict], list[Problem]]:
    """Weight labels from a garment catalogue: rows with ``garment`` and ``grams`` and/or ``weight_class``;
    a class that disagrees with the grams under ``thresholds``, or a garment listed twice with two weights,
    is a problem, a malformed row an error naming its line and column."""
    table = read_catalogue_table(path)
    if "garment" not in table.columns or not ({"grams", "weight_class"} & set(table.columns)):
        raise CaptureImportError(
            f"{path}: a catalogue needs a 'garment' column and 'grams' or 'weight_class'; found {list(table.columns)}"
        )
    labels, problems = {}, []
    for line_no, row in zip(table.index + 2, table.to_dict("records"), strict=True):
        where = f"{path}:{line_no}"
        gid, grams, wc = _catalogue_row(row, where)
        if grams == grams:
            from_grams = weight_class_from_grams(grams, thresholds)
            if wc is not None and wc != from_grams:
                reason = (
                    f"garment {gid} weighs {grams:g} g, which is {from_grams!r} with thresholds {thresholds}, but "
                    f"is labelled {wc!r}"
                )
                fix = "fix grams or weight_class, or the weight thresholds in params.yaml"
                problems.append(Problem(where, reason, fix, "garment", gid))
                continue
            wc = from_grams
        if gid in labels:  # the same row twice is harmless; two weights, even of one class, are a conflict
            first = labels[gid]
            if first["weight_class"] != wc or not (
                first["grams"] == grams or grams != grams and first["grams"] != first["grams"]
            ):
                reason = (
                    f"garment {gid} has conflicting weight labels: {first['weight_class']!r} "
                    f"({first['grams']:g} g, {first['where']}) and {wc!r} ({grams:g} g) here"
                )
                problems.append(Problem(where, reason, "keep one row per garment", "garment", gid))
            continue
        labels[gid] = {"weight_class": wc, "grams": grams, "where": where}
    return labels, problems


def _catalogue_row(row: dict, where: str) -> tuple[str, float, str | None]:
    """(garment id, grams or NaN, weight class or None) of one catalogue row, or an error naming the column."""
    gid = str(row["garment"]).strip()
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
    return gid, grams, wc
