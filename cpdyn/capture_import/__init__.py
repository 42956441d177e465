"""Step 1, capture import: find every RGB-D frame, validate it, and write a manifest.

``run_stage(cfg, paths)`` (``run``) is the stage's entry point (``import_captures(cfg, out)`` is it without
the metrics file, as ``cpdyn import`` runs it). Its parts, by job:

* ``layouts``: the two layouts (cpdyn's raw capture sessions and the published release), found and
  scanned into one row per frame file;
* ``images``: what a PNG or JPEG declares in its header, and what decoding it finds;
* ``label_files``: the release's split CSVs and the garment catalogue (its one reader);
* ``checks``: pure functions from what was found to the problems in it;
* ``run``: what is left out, the manifest, the video table and the summary, written atomically.

The source is only read, never modified. Problems are collected as ``Problem`` rows;
``on_error: fail`` raises one ``CaptureImportError`` listing them, ``skip`` leaves the affected
frames or videos out and lists every skipped file with its reason.
"""

from cpdyn.capture_import.images import declared_size, inspect_image
from cpdyn.capture_import.label_files import read_catalogue, read_catalogue_table, read_release_csvs
from cpdyn.capture_import.layouts import detect_layout, read_session
from cpdyn.capture_import.problems import CaptureImportError, Problem
from cpdyn.capture_import.run import ImportPaths, ImportResult, import_captures, run_stage

__all__ = [
    "CaptureImportError",
    "ImportPaths",
    "ImportResult",
    "Problem",
    "declared_size",
    "detect_layout",
    "import_captures",
    "inspect_image",
    "read_catalogue",
    "read_catalogue_table",
    "read_release_csvs",
    "read_session",
    "run_stage",
]
