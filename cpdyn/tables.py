"""Reading the files one stage hands to the next: a missing, cut or altered table is a ``CpdynError``
that names the file and the stage to rerun, never a ``KeyError`` deep in a later stage."""

from __future__ import annotations

import csv
import os
from pathlib import Path

import pandas as pd

from cpdyn.errors import CpdynError

# the columns a later stage reads from each table (a stage may write more)
MANIFEST_COLUMNS = ("video_id", "garment", "shape", "weight_class", "drop", "frame", "rgb_path", "depth_path")
VIDEOS_COLUMNS = ("video_id", "garment", "shape", "weight_class", "drop", "frames")
SPLIT_COLUMNS = ("video_id", "split")


def read_stage_table(path: str | os.PathLike, stage: str, columns: tuple[str, ...] = ()) -> pd.DataFrame:
    """The CSV table ``path`` written by the DVC stage ``stage``: every row as many fields as the header, the
    ``columns`` present and none of them empty. Anything else is a ``CpdynError`` saying to rerun ``stage``."""
    path = Path(path)
    rerun = f"run the {stage} stage again (dvc repro -f {stage})"
    if not path.is_file():
        raise CpdynError(f"{path} is missing: {rerun.replace(' again', ' first')}")
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            rows = csv.reader(fh)
            header = next(rows, None)
            if not header:
                raise CpdynError(f"{path} is empty (no header line): {rerun}")
            for line, row in enumerate(rows, start=2):
                if len(row) != len(header):
                    raise CpdynError(
                        f"{path}: line {line} has {len(row)} fields where the header has {len(header)} (the file was "
                        f"cut or edited): {rerun}"
                    )
        table = pd.read_csv(path)
    except (UnicodeDecodeError, csv.Error, pd.errors.ParserError, pd.errors.EmptyDataError) as err:
        raise CpdynError(f"{path} cannot be read as the CSV the {stage} stage writes ({err}): {rerun}") from None
    missing = [c for c in columns if c not in table.columns]
    if missing:
        raise CpdynError(f"{path} lacks the column(s) {', '.join(missing)}: {rerun}")
    for c in columns:
        empty = table[c].isna()
        if empty.any():
            raise CpdynError(f"{path}: line {int(empty.to_numpy().argmax()) + 2} has no {c}: {rerun}")
    return table


def read_csv_strict(path: Path, error: type[CpdynError] = CpdynError) -> pd.DataFrame:
    """A CSV as strings: UTF-8 (a BOM is accepted), any newline, header names stripped; a row with more or
    fewer fields than the header is an ``error`` naming its line."""
    import csv

    try:
        with open(path, newline="", encoding="utf-8-sig") as fh:
            rows = list(csv.reader(fh))
    except UnicodeDecodeError as exc:
        raise error(f"{path}: is not UTF-8 text ({exc.reason} at byte {exc.start}); save it as UTF-8") from None
    except csv.Error as exc:
        raise error(f"{path}: cannot be read as CSV ({exc}); fix the file") from None
    rows = [r for r in rows if r]  # blank lines
    if not rows:
        raise error(f"{path}: the file is empty; give a header line and one row per entry")
    header = [h.strip() for h in rows[0]]
    repeated = sorted({h for h in header if [x.lower() for x in header].count(h.lower()) > 1})
    if repeated:
        raise error(f"{path}: line 1 names column(s) {', '.join(repeated)} more than once; keep one of each")
    for line, r in enumerate(rows[1:], start=2):
        if len(r) != len(header):
            raise error(
                f"{path}: line {line} has {len(r)} fields where the header has {len(header)}; "
                "give every row as many fields as the header"
            )
    return pd.DataFrame(rows[1:], columns=header, dtype=str)
