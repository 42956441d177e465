"""The schema's shared parts: ``param(...)`` (a field's checks: a type from the annotation, and ``choices``,
``minimum``, ``maximum``), ``check_value`` and ``check_fields`` (each value checked once, whether a config is read
from the file, ``cpdyn.config``, or built in code), the bounds every section shares, and every parser of a list,
pair or named choice. Each section's dataclass is a module of ``cpdyn/sections/``.

A parameter is added in three places: ``params.yaml``, its section's dataclass, and the code that reads it."""

from __future__ import annotations

import dataclasses
import difflib
from dataclasses import field
from typing import Any

from cpdyn.errors import ParamError

_MISSING = dataclasses.MISSING


def param(default=_MISSING, *, choices=None, minimum=None, maximum=None, doc: str = "") -> Any:
    """A dataclass field with its checks (``choices``, ``minimum``, ``maximum``) in its metadata."""
    meta = {"choices": choices, "minimum": minimum, "maximum": maximum, "doc": doc}
    return field(default=default, metadata=meta)


PRECISIONS = ("fp32", "bf16")  # fp32: the reference, the same recipe on every machine; bf16: an explicit choice


# "auto" once probed the CPU (bf16 where AMX or AVX-512 BF16 was found): the same params then gave other
# numbers, and another verdict, on another CPU. It is refused with this hint.
REMOVED_VALUES = {
    "auto": "precision auto was removed (it picked bf16 or fp32 from the CPU's flags, so the numbers changed with "
    "the machine); set fp32 (the reference) or bf16"
}


SEED_MAX = 2**32 - 1  # numpy's and torch's seeds alike


HEAD_NAMES = ("paper", "relu-dropout")


MAX_HEAD_WIDTH = 65536


DEVICE_NAME = r"auto|cpu|mps|cuda(:\d+)?"


def head_widths(head: str) -> tuple[int, ...] | None:
    """The hidden widths of a Linear-only classifier head (``"1024,256"``), or None for a named head
    (``paper``, ``relu-dropout``); anything else is a ``ParamError``."""
    if str(head) in HEAD_NAMES:
        return None
    fix = f"use {' or '.join(HEAD_NAMES)} or hidden widths such as '1024,256' (params.yaml ablation.head)"
    try:
        widths = tuple(int(h) for h in str(head).split(",") if h.strip())
    except ValueError:
        raise ParamError(f"ablation.head {head!r}: {fix}") from None
    if not all(1 <= w <= MAX_HEAD_WIDTH for w in widths):
        raise ParamError(f"ablation.head {head!r}: every width must be in 1..{MAX_HEAD_WIDTH}; {fix}")
    return widths


def check_value(key: str, value, meta) -> str | None:
    """What ``value`` of the field ``key`` should be by its ``param(...)`` checks (``one of ...``, ``>= lo``,
    ``<= hi``), or None when it passes: the one check of choices and ranges, for a config read from params.yaml
    (``config.build``) and one built in code (``check_fields``) alike."""
    choices, lo, hi = meta.get("choices"), meta.get("minimum"), meta.get("maximum")
    if choices is not None and value not in choices:
        hint = REMOVED_VALUES.get(value) if key.endswith(".precision") else None
        return f"one of {', '.join(map(str, choices))}" + (f" ({hint})" if hint else "")
    if lo is not None and value < lo:
        return f">= {lo}"
    if hi is not None and value > hi:
        return f"<= {hi}"
    return None


def check_fields(obj, section: str) -> None:
    """Each field of the config ``obj`` within its ``param(...)`` checks (``check_value``): a config built in code
    is held to the same rules as one read from ``params.yaml``."""
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        expected = check_value(f"{section}.{f.name}", value, f.metadata)
        if expected is not None:
            raise ParamError(f"{section}.{f.name} must be {expected}, got {value!r}")


def pick(cls: type, cfg):
    """A dataclass ``cls`` whose fields are taken by name from ``cfg`` (a stage config that has them all)."""
    return cls(**{f.name: getattr(cfg, f.name) for f in dataclasses.fields(cls)})


# The parsers of the params that hold lists, pairs or named choices: each value is read here once, into plain
# Python values, with an error that names its params.yaml key (``ablation.grid.plan`` holds step 3's).


def split_names(value) -> tuple[str, ...]:
    """``" paper, sequence "`` (or a list) -> ``("paper", "sequence")``: a comma-separated list's names, unchecked."""
    return tuple(str(v).strip() for v in (value.split(",") if isinstance(value, str) else value) if str(v).strip())


def parse_list(value, allowed: tuple[str, ...], name: str) -> list[str]:
    """``"alexnet,vgg16"`` (or a list) -> checked list; a clear error names the param."""
    items = list(split_names(value))
    bad = [v for v in items if v not in allowed]
    if bad or not items:
        near = difflib.get_close_matches(bad[0], allowed, n=1) if bad else []
        raise ParamError(
            f"params.yaml {name}: {', '.join(bad) or 'nothing'} not allowed"
            + (f" (did you mean {near[0]}?)" if near else "")
            + f"; choose from {', '.join(allowed)} (comma-separated)"
        )
    return items


def parse_select(value, backbones: list[str], modalities: list[str]) -> tuple[str, str] | None:
    """``best`` -> None (chosen on the validation garments), or ``backbone-modality`` -> that cell, which must
    be in the grid."""
    text = str(value).strip()
    if text == "best":
        return None
    backbone, _, modality = text.rpartition("-")
    if backbone not in backbones or modality not in modalities:
        cells = ", ".join(f"{b}-{m}" for b in backbones for m in modalities)
        raise ParamError(
            f"ablation.select {value!r}: use best (the grid's best cell on the validation garments) or one of the "
            f"grid's cells: {cells} (params.yaml)"
        )
    return backbone, modality


def parse_extractors(value: str, backbones: list[str], registered: tuple[str, ...]) -> list[str]:
    """``all`` -> every backbone of the grid (``backbones``); else the comma-separated backbones of
    ``ablation.extractors``, each one of the ``registered``."""
    if str(value).strip() == "all":
        return list(backbones)
    return parse_list(value, registered, "ablation.extractors")


def parse_backbone_lr(value: str, backbones: tuple[str, ...]) -> dict[str, float]:
    """``"alexnet:0.0003,vgg16:0.0003"`` -> {backbone: peak lr}: each backbone's own rate (the rest train at
    ``lr``), every name one of the registered ``backbones`` (one the grid may leave out) and every rate a
    number > 0."""
    out: dict[str, float] = {}
    for item in filter(None, (v.strip() for v in str(value).split(","))):
        name, _, rate = item.partition(":")
        try:
            lr = float(rate)
        except ValueError:
            lr = -1.0
        if name not in backbones or lr <= 0 or name in out:
            raise ParamError(
                f"ablation.backbone_lr {value!r}: give backbone:lr pairs, comma-separated, each backbone once and "
                f"one of {', '.join(backbones)}, each lr > 0, e.g. alexnet:0.0003 ('' for "
                "none: every backbone at ablation.lr) (params.yaml)"
            )
        out[name] = lr
    return out


def parse_folds(value, numbers: dict[str, set[int]] | None) -> list[int]:
    """``ablation.folds`` as fold numbers: ``all`` is every garment number that every shape of the data has
    (``numbers``: per shape, its garment numbers, ``splits.shape_garment_numbers``), a list is checked against
    them. A number that some shapes lack is never a fold: ``all`` leaves it out (``untested_garments`` names the
    garments that then always train), a list naming it is an error that says which shapes lack it. Without the
    data (``numbers`` None: the params check before any stage) only the form is checked."""
    text = str(value).strip()
    usage = "use all, or a comma-separated list of garment numbers (params.yaml ablation.folds)"
    if text == "all":
        folds = None
    else:
        try:
            folds = [int(v) for v in text.split(",")]
        except ValueError:
            folds = []
        if not folds or any(f < 1 for f in folds) or len(set(folds)) != len(folds):
            raise ParamError(f"folds {value!r}: {usage}")
    if numbers is None:
        return folds or []
    common = sorted(set.intersection(*map(set, numbers.values()))) if numbers else []
    if folds is None:
        if not common:
            raise ParamError(
                f"folds all: no garment number is shared by every shape ({_numbering(numbers)}): a fold holds "
                "garment k of every shape out, so number the garments of each shape from 1 (<shape>_<number>)"
            )
        return common
    for f in folds:
        lacking = sorted(shape for shape, own in numbers.items() if f not in own)
        if lacking:
            raise ParamError(
                f"folds {value!r}: fold {f} holds out garment {f} of every shape, but {', '.join(lacking)} "
                f"{'has' if len(lacking) == 1 else 'have'} no garment {f} ({_numbering(numbers)}): {usage}, "
                f"from the numbers every shape has ({', '.join(map(str, common)) or 'none'})"
            )
    return folds


def _numbering(numbers: dict[str, set[int]]) -> str:
    return "; ".join(f"{shape} {', '.join(map(str, sorted(own)))}" for shape, own in sorted(numbers.items()))


def parse_learning_curve(value) -> list[int]:
    """``"2,4"`` -> [2, 4]: training drops per garment of the learning curve's extra runs ("" for none)."""
    text = str(value).strip()
    if not text:
        return []
    try:
        drops = sorted({int(v) for v in text.split(",")})
    except ValueError:
        drops = [0]
    if any(d < 1 for d in drops):
        raise ParamError(
            f"learning_curve {value!r}: comma-separated numbers of training drops per garment, each >= 1, or '' "
            f"(params.yaml ablation.learning_curve)"
        )
    return drops


def parse_pool(pool) -> str:
    """``backbone`` (torchvision's pooling: AlexNet 6 x 6, VGG16 7 x 7) or a side such as ``3``."""
    text = str(pool).strip()
    if text == "backbone" or (text.isdigit() and 1 <= int(text) <= 15):
        return text
    raise ParamError(
        f"pool {pool!r}: use backbone (torchvision's 6x6 / 7x7) or a side from 1 to 15 (params.yaml ablation.pool)"
    )
