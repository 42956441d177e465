"""Each stage's parameters, read from ``params.yaml`` and checked: the loader over ``cpdyn.sections``.

``params.yaml`` is the one place a value is set. A stage notebook calls ``load("ablation", params_path,
overrides)`` and gets an ``AblationConfig``; the command line does the same. Every key of a section
is a field of its dataclass and every field a key (a missing, unknown or ill-typed key is a
``ParamError`` naming the file, the key and the fix). ``check_params`` checks the whole file (the first
stage of ``dvc repro``).

Each section's dataclass is a module of ``cpdyn/sections/`` (``SECTIONS``), imported by name when the section is
read or its class named (``config.AblationConfig``, the one import path of a section's class): this module imports
none of them, so a stage depends on the sections it reads only, and a new key of one section reruns only the
stages that read it (``tests/test_stage_deps.py`` checks that each stage's deps hold exactly the section modules
of its ``params:``)."""

from __future__ import annotations

import dataclasses
import difflib
import importlib
import os
from pathlib import Path
from typing import get_type_hints

from cpdyn.errors import ParamError
from cpdyn.params_schema import (  # noqa: F401 (the schema's shared bounds, named by config.X too)
    DEVICE_NAME,
    HEAD_NAMES,
    MAX_HEAD_WIDTH,
    PRECISIONS,
    REMOVED_VALUES,
    SEED_MAX,
    check_fields,
    check_value,
    head_widths,
    param,
    pick,
)

# section -> (its module, its class): the module is imported when the section is read
SECTIONS: dict[str, tuple[str, str]] = {
    "import": ("cpdyn.sections.capture_import", "ImportConfig"),
    "segment": ("cpdyn.sections.segment", "SegmentConfig"),
    "ablation": ("cpdyn.sections.ablation", "AblationConfig"),
    "lstm": ("cpdyn.sections.lstm", "LstmConfig"),
    "continuous": ("cpdyn.sections.continuous", "ContinuousConfig"),
    "report": ("cpdyn.sections.report", "ReportConfig"),
    "run": ("cpdyn.sections.run", "RunConfig"),
}
# a class of a section's module that is not the section's own, by the module that holds it
SECTION_PARTS = {"TrainConfig": "cpdyn.sections.ablation"}  # the training part of ablation:


def section_modules() -> dict[str, str]:
    """class name -> the ``cpdyn.sections`` module that defines it (what ``config.X`` imports)."""
    return {cls: module for module, cls in SECTIONS.values()} | SECTION_PARTS


def section_class(section: str) -> type:
    """The dataclass of ``section`` (a key of ``SECTIONS``), its module imported now."""
    module, name = SECTIONS[section]
    return getattr(importlib.import_module(module), name)


def section_classes() -> dict[str, type]:
    """section -> its dataclass, for every section (each module imported)."""
    return {section: section_class(section) for section in SECTIONS}


def __getattr__(name: str):
    """``config.AblationConfig`` and the other section classes, each imported from its module when first named."""
    module = section_modules().get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)


# DVC (3.x) leaves every key of these names, at any depth, out of a stage's run-cache key
# (dvc/stage/cache.py excludes dvc_data's Meta.PARAM_SIZE and PARAM_NFILES, meant for file sizes): a param
# so named could change and DVC would restore the output of the old value. No param here has one of them.
RUN_CACHE_IGNORED_KEYS = ("size", "nfiles")


# old key -> (its replacement, why), for a clear error on an old params.yaml
RENAMED = {
    "segment.size": (
        "input_px",
        f"DVC's run cache ignores params named {' or '.join(RUN_CACHE_IGNORED_KEYS)}, so a change to one would "
        "restore a stale result",
    ),
    "ablation.val_frac": ("val_garments", "validation holds out whole garments, never drops of training garments"),
    "ablation.select_backbone": ("select", "best (the grid's best on the validation garments) or backbone-modality"),
    "ablation.select_modality": ("select", "best (the grid's best on the validation garments) or backbone-modality"),
    "ablation.frame_stride_unselected": ("grid_frame_stride", "every cell of the grid sees the same frames"),
}


def default_params_path() -> Path:
    """``params.yaml`` in the working folder, else the one of the cpdyn checkout this package is in."""
    here = Path("params.yaml")
    if here.is_file():
        return here
    return Path(__file__).resolve().parents[1] / "params.yaml"


def read_params(params_path: str | os.PathLike) -> dict:
    """The whole ``params.yaml`` as a dict, with an error naming the file when it is missing or not YAML."""
    import yaml

    path = Path(params_path)
    if not path.is_file():
        raise ParamError(f"{path}: no such params file; pass the params.yaml of the cpdyn checkout")
    try:
        data = yaml.load(path.read_text(encoding="utf-8-sig"), Loader=_unique_key_loader())
    except _DuplicateKey as exc:
        raise ParamError(
            f"{path}: line {exc.line}: key {exc.key!r} appears twice in one mapping (DVC refuses the file, and "
            f"YAML readers that take the last value disagree with it); keep one"
        ) from None
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        raise ParamError(f"{path}: not valid YAML ({exc}); fix the file (git diff shows what changed)") from None
    if not isinstance(data, dict):
        raise ParamError(f"{path}: expected a mapping of sections (import:, segment:, ...), got {type(data).__name__}")
    return data


class _DuplicateKey(Exception):
    def __init__(self, key, line: int):
        super().__init__(key)
        self.key, self.line = key, line


def _unique_key_loader():
    import yaml

    class Loader(yaml.SafeLoader):
        """PyYAML's safe loader, refusing a key given twice in one mapping (PyYAML keeps the last one)."""

        def construct_mapping(self, node, deep=False):
            seen = set()
            for key_node, _ in node.value:
                key = self.construct_object(key_node, deep=True)
                if key in seen:
                    raise _DuplicateKey(key, key_node.start_mark.line + 1)
                seen.add(key)
            return super().construct_mapping(node, deep)

    return Loader


def parse_overrides(overrides) -> dict:
    """An overrides mapping, or its JSON/YAML text (``papermill -p overrides '{"epochs": 2}'``)."""
    import yaml

    if overrides is None or overrides == "":
        return {}
    if isinstance(overrides, str):
        try:
            overrides = yaml.safe_load(overrides)
        except yaml.YAMLError as exc:
            raise ParamError(f"overrides {overrides!r} are not JSON or YAML ({exc})") from None
    if not isinstance(overrides, dict):
        raise ParamError(f"overrides must be a mapping such as {{'epochs': 2}}, got {overrides!r}")
    return dict(overrides)


def load(section: str, params_path: str | os.PathLike | None = None, overrides=None):
    """The dataclass of ``section`` from ``params_path`` (default: ``default_params_path()``), with
    ``overrides`` (a mapping or its JSON text) applied on top, every value checked."""
    if section not in SECTIONS:
        raise ParamError(f"no params section {section!r}; sections: {', '.join(SECTIONS)}")
    path = Path(params_path) if params_path else default_params_path()
    params = read_params(path)
    values = params.get(section)
    if not isinstance(values, dict):
        raise ParamError(f"{path}: no section {section}: (a mapping of its keys); restore it from git")
    given = parse_overrides(overrides)
    where = str(path) + (f" with overrides {', '.join(map(str, given))}" if given else "")
    return build(section, {**values, **given}, where)


def check_params(params_path: str | os.PathLike) -> dict:
    """Every section of ``params_path`` built and checked (unknown keys with "did you mean", missing keys,
    types and ranges), every section known, and no key at any depth named as one DVC leaves out of its
    comparison (``RUN_CACHE_IGNORED_KEYS``: a change to it would never rerun a stage, so cpdyn's own checks
    would never see it). Returns section -> its config; the first fault is a ``ParamError``."""
    path = Path(params_path)
    params = read_params(path)
    unknown = [s for s in params if s not in SECTIONS]
    if unknown:
        near = difflib.get_close_matches(str(unknown[0]), list(SECTIONS), n=1)
        hint = f"did you mean {near[0]}?" if near else f"the sections are {', '.join(SECTIONS)}"
        raise ParamError(f"{path}: unknown section {unknown[0]}: {hint}")
    for where, key in _keys(params):
        if key in RUN_CACHE_IGNORED_KEYS:
            renamed = RENAMED.get(where)
            fix = f"rename it {where.rsplit('.', 1)[0]}.{renamed[0]}" if renamed else "rename or remove it"
            raise ParamError(
                f"{path}: key {where}: DVC leaves params named {' or '.join(RUN_CACHE_IGNORED_KEYS)} out of its "
                f"comparison, so a change to it would never rerun a stage; {fix}"
            )
    configs = {section: load(section, path) for section in SECTIONS}
    step4, step5 = configs["lstm"].window, configs["continuous"].window
    if step4 != step5:
        raise ParamError(
            f"{path}: continuous.window ({step5}) differs from lstm.window ({step4}): step 5 reads the paper's LSTM "
            "over the windows it was trained on; set both to the same number of frames"
        )
    return configs


def _keys(values: dict, prefix: str = ""):
    """(dotted path, key) of every mapping key of ``values``, at any depth."""
    for key, value in values.items():
        where = f"{prefix}{key}"
        yield where, str(key)
        if isinstance(value, dict):
            yield from _keys(value, where + ".")


def load_stage(stage: str, params_path: str | os.PathLike | None = None, overrides=None):
    """``(config, run)`` of a training or evaluation stage: its own section and ``run:``. In ``overrides``
    a plain key is the stage's (``{"epochs": 2}``), ``run.KEY`` is ``run:``'s (``{"run.nproc": 2}``)."""
    own, run = {}, {}
    for key, value in parse_overrides(overrides).items():
        head, _, rest = str(key).partition(".")
        if not rest:
            own[key] = value
        elif head == "run":
            run[rest] = value
        elif head == stage:
            own[rest] = value
        else:
            raise ParamError(f"override {key!r}: the {stage} stage reads {stage}: and run:, not {head}:")
    return load(stage, params_path, own), load("run", params_path, run)


def build(section: str, values: dict, where: str = "params.yaml"):
    """``section``'s dataclass (``section_class``) from ``values``: every field present, no unknown key, each value
    coerced."""
    cls = section_class(section)
    names = [f.name for f in dataclasses.fields(cls)]
    unknown = [k for k in values if k not in names]
    if unknown:
        k = unknown[0]
        near = difflib.get_close_matches(str(k), names, n=1)
        hint = f"did you mean {near[0]}?" if near else f"its keys are {', '.join(names)}"
        if f"{section}.{k}" in RENAMED:
            new, why = RENAMED[f"{section}.{k}"]
            hint = f"it is now {section}.{new} ({why}); rename it"
        raise ParamError(f"{where}: unknown key {section}.{k}: {hint}")
    missing = [n for n in names if n not in values]
    if missing:
        raise ParamError(
            f"{where}: section {section}: lacks {', '.join(missing)}; add them (see "
            f"{cls.__module__.replace('.', '/')}.py {cls.__name__} for what each means)"
        )
    hints = get_type_hints(cls)
    kwargs = {
        f.name: _coerce(f"{section}.{f.name}", hints[f.name], values[f.name], f.metadata, where)
        for f in dataclasses.fields(cls)
    }
    try:
        return cls(**kwargs)
    except ParamError as exc:
        raise ParamError(f"{where}: {exc}") from None


def _coerce(key: str, kind: type, value, meta, where: str):
    def bad(expected: str):
        return ParamError(f"{where}: {key} must be {expected}, got {value!r}; fix it there (or in the overrides)")

    if kind is bool:
        if isinstance(value, bool):
            out = value
        elif str(value).strip().lower() in ("true", "yes", "1"):
            out = True
        elif str(value).strip().lower() in ("false", "no", "0"):
            out = False
        else:
            raise bad("true or false")
    elif kind is int:
        if isinstance(value, bool):
            raise bad("a whole number")
        try:
            out = int(str(value).strip()) if not isinstance(value, int) else value
        except ValueError:
            raise bad("a whole number") from None
    elif kind is float:
        if isinstance(value, bool):
            raise bad("a number")
        try:
            out = float(value)
        except (TypeError, ValueError):
            raise bad("a number") from None
        if out != out or out in (float("inf"), float("-inf")):
            raise bad("a finite number")
    else:
        if isinstance(value, (dict, list)) or value is None:
            raise bad("a single value (comma-separated text for lists)")
        out = str(value)
    expected = check_value(key, out, meta)
    if expected is not None:
        raise bad(expected)
    return out
