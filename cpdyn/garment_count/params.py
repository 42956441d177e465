"""How the study reads its own sections of its params file (``studies/garment_count/params.yaml``): ``catalogue:``
(``catalogue.CatalogueConfig``: what the captures stage draws and simulates) and ``curve:``
(``curve.CurveConfig``: the curve's fixed garments, points and trend). Each section's class lives with its stage's
code, so a new key of one reruns only that section's stage. The stages the study shares with the default pipeline
read their own sections of the same file (the weight classes' thresholds are ``import:``'s); the curve's training
recipe is the default pipeline's (``params.yaml``'s ``ablation:`` and ``lstm:``)."""

from __future__ import annotations

import dataclasses
import os

import yaml

from cpdyn.errors import ParamError


def load(params_path: str | os.PathLike, section: str, cls, overrides: dict | None = None):
    """``section`` of ``params_path`` as the dataclass ``cls``, with ``overrides`` (its keys) on top: every key
    present, none unknown, each checked."""
    try:
        values = (yaml.safe_load(open(params_path)) or {}).get(section)
    except (OSError, yaml.YAMLError) as err:
        raise ParamError(f"{params_path} cannot be read ({err})") from None
    if not isinstance(values, dict):
        raise ParamError(f"{params_path}: no section {section}: (a mapping of its keys)")
    values = {**values, **(overrides or {})}
    names = [f.name for f in dataclasses.fields(cls)]
    unknown, missing = sorted(set(values) - set(names)), [n for n in names if n not in values]
    if unknown or missing:
        raise ParamError(
            f"{params_path}: section {section}: "
            + (f"unknown key(s) {', '.join(unknown)}" if unknown else f"lacks {', '.join(missing)}")
            + f" ({cls.__module__.replace('.', '/')}.py says what each key means)"
        )
    try:
        return cls(**values)
    except (ParamError, TypeError) as err:
        raise ParamError(f"{params_path}: {err}") from None
