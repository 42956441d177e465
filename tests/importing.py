"""The capture import as the tests call it: the params.yaml ``import:`` section with a source and overrides."""

from __future__ import annotations

from pathlib import Path

from cpdyn import config
from cpdyn.capture_import import import_captures

PARAMS = Path(__file__).resolve().parent.parent / "params.yaml"


def import_config(source, **overrides) -> config.ImportConfig:
    """``import:`` of the project's params.yaml, with ``source`` and ``overrides`` (``on_error="skip"`` ...)."""
    values = {"source": str(source), **{k: str(v) if isinstance(v, Path) else v for k, v in overrides.items()}}
    return config.load("import", PARAMS, values)


def run_import(source, out, *, workers=None, progress=False, **overrides):
    """``import_captures`` of ``source`` into ``out`` with the project's params and ``overrides``."""
    return import_captures(import_config(source, **overrides), out, workers=workers, progress=progress)
