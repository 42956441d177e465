"""cpdyn.config: every stage's params come from params.yaml, checked, and from nowhere else."""

import ast
import dataclasses
import importlib
import inspect
import json
import re
from pathlib import Path

import pytest
import yaml

from cpdyn import checkpoints, config
from cpdyn.errors import ParamError
from tests.conftest import REPO

PARAMS = yaml.safe_load((REPO / "params.yaml").read_text())
KEYS = {k for section in PARAMS.values() for k in section}
STAGE_NOTEBOOKS = sorted((REPO / "notebooks").glob("0*.ipynb"))


def _write(tmp_path, section, **changes):
    params = yaml.safe_load((REPO / "params.yaml").read_text())
    params[section].update(changes)
    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump(params))
    return path


def test_every_section_of_params_yaml_is_its_dataclass_field_for_field():
    assert set(PARAMS) == set(config.SECTIONS)
    for section, cls in config.section_classes().items():
        cfg = config.load(section, REPO / "params.yaml")
        assert isinstance(cfg, cls)
        names = [f.name for f in dataclasses.fields(cls)]
        assert sorted(names) == sorted(PARAMS[section]) and len(names) == len(PARAMS[section]), section
        for name, value in PARAMS[section].items():
            assert getattr(cfg, name) == value or str(getattr(cfg, name)) == str(value), (section, name)


@pytest.mark.parametrize(
    "section, key, value, message",
    [
        ("segment", "input_px", "big", "segment.input_px must be a whole number, got 'big'"),
        ("segment", "input_px", 8, "segment.input_px must be >= 16, got 8"),
        ("segment", "crop", "box", "segment.crop must be one of video, frame, none, got 'box'"),
        ("ablation", "epochs", 2.5, "ablation.epochs must be a whole number, got 2.5"),
        ("ablation", "epochs", True, "ablation.epochs must be a whole number, got True"),
        ("ablation", "augment_flip", "maybe", "ablation.augment_flip must be true or false, got 'maybe'"),
        ("ablation", "lr", "fast", "ablation.lr must be a number, got 'fast'"),
        ("ablation", "backbones", ["alexnet"], "ablation.backbones must be a single value"),
        ("lstm", "precision", "fp16", "lstm.precision must be one of fp32, bf16, got 'fp16'"),
        ("ablation", "precision", "auto", "precision auto was removed (it picked bf16 or fp32 from the CPU's flags"),
        ("continuous", "margin", float("nan"), "continuous.margin must be a finite number"),
        ("import", "on_error", "ignore", "import.on_error must be one of fail, skip"),
        ("import", "heavy_min_g", 100, "import.light_max_g (180) must be below import.heavy_min_g (100)"),
        ("segment", "hue_min", 100, "segment.hue_min (100) must not exceed segment.hue_max (90)"),
        ("run", "nproc", 0, "run.nproc must be >= 1, got 0"),
    ],
)
def test_a_bad_value_is_a_param_error_naming_the_file_and_the_key(tmp_path, section, key, value, message):
    path = _write(tmp_path, section, **{key: value})
    with pytest.raises(ParamError) as err:
        config.load(section, path)
    assert str(err.value).startswith(f"{path}: ") and message in str(err.value)


def test_unknown_and_missing_keys_are_named_with_the_fix(tmp_path):
    with pytest.raises(ParamError, match=r"unknown key segment.input_pxx: did you mean input_px\?"):
        config.load("segment", _write(tmp_path, "segment", input_pxx=96))
    params = yaml.safe_load((REPO / "params.yaml").read_text())
    del params["lstm"]["gamma"]
    (tmp_path / "p.yaml").write_text(yaml.safe_dump(params))
    with pytest.raises(ParamError, match=r"section lstm: lacks gamma; add them \(see cpdyn/sections/lstm.py Lstm"):
        config.load("lstm", tmp_path / "p.yaml")
    (tmp_path / "broken.yaml").write_text("segment: [1, 2\n")
    with pytest.raises(ParamError, match="not valid YAML"):
        config.load("segment", tmp_path / "broken.yaml")
    with pytest.raises(ParamError, match="no such params file"):
        config.load("segment", tmp_path / "params.yml")


def _keys_at_every_depth(tree):
    if isinstance(tree, dict):
        for key, value in tree.items():
            yield key
            yield from _keys_at_every_depth(value)


def test_no_param_key_is_one_dvc_leaves_out_of_its_run_cache_key():
    """DVC hashes a stage's params into its run-cache key but drops keys named like file metadata (size,
    nfiles) at any depth: a param so named could change and dvc repro would restore the old value's output."""
    from dvc.stage.cache import _get_cache_hash

    def key_of(params):
        return _get_cache_hash({"cmd": "c", "params": {"params.yaml": params}, "outs": []}, key=True)

    for ignored in config.RUN_CACHE_IGNORED_KEYS:  # the list is DVC's: these keys do not move the key
        assert key_of({"s": {ignored: 1, "other": 1}}) == key_of({"s": {ignored: 2, "other": 1}}), ignored
    keys = set(_keys_at_every_depth(PARAMS))
    assert not keys & set(config.RUN_CACHE_IGNORED_KEYS)
    for section, values in PARAMS.items():  # and every key of params.yaml does move it
        for key, value in values.items():
            other = not value if isinstance(value, bool) else f"{value}-changed"
            assert key_of({section: values}) != key_of({section: {**values, key: other}}), f"{section}.{key}"
    for cls in config.section_classes().values():
        assert not {f.name for f in dataclasses.fields(cls)} & set(config.RUN_CACHE_IGNORED_KEYS), cls


def test_a_params_file_with_a_renamed_key_is_told_its_new_name(tmp_path):
    params = yaml.safe_load((REPO / "params.yaml").read_text())
    params["segment"]["size"] = params["segment"].pop("input_px")
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params))
    with pytest.raises(ParamError, match=r"unknown key segment.size: it is now segment.input_px \(DVC's run cache"):
        config.load("segment", tmp_path / "params.yaml")


def test_overrides_as_a_mapping_or_its_json_text_replace_params_yaml_values():
    path = REPO / "params.yaml"
    assert config.load("lstm", path, {"epochs": 2}).epochs == 2
    assert config.load("lstm", path, '{"epochs": 3, "lr": 0.01}').lr == 0.01
    assert config.load("lstm", path, "").epochs == PARAMS["lstm"]["epochs"]
    cfg, run = config.load_stage("ablation", path, {"epochs": 1, "run.nproc": 2, "ablation.seed": 7})
    assert (cfg.epochs, cfg.seed, run.nproc, run.device) == (1, 7, 2, PARAMS["run"]["device"])
    with pytest.raises(ParamError, match=r"with overrides window: continuous.window must be >= 1, got 0"):
        config.load("continuous", path, {"window": 0})
    with pytest.raises(ParamError, match="the lstm stage reads lstm: and run:, not segment:"):
        config.load_stage("lstm", path, {"segment.input_px": 32})
    with pytest.raises(ParamError, match="unknown key lstm.epoch: did you mean epochs"):
        config.load("lstm", path, {"epoch": 2})


def test_a_cell_trains_with_the_train_config_fields_of_the_ablation_section():
    from cpdyn.ablation.grid import fold_runs as ab_fold_runs
    from cpdyn.ablation.grid import plan

    cfg = config.load("ablation", REPO / "params.yaml")
    four = {shape: {1, 2, 3, 4} for shape in ("pant", "shirt", "sweater", "towel", "tshirt")}  # the sample's garments
    planned = plan(cfg, four)
    train, folds, specs = planned.train, planned.folds, planned.grid
    assert type(train) is config.TrainConfig and isinstance(cfg, config.TrainConfig)  # the section extends it
    assert dataclasses.asdict(train) == {f.name: getattr(cfg, f.name) for f in dataclasses.fields(config.TrainConfig)}
    assert train.augment_rotate_deg == cfg.augment_rotate_deg and folds == [1, 2, 3, 4] and specs  # the default
    one = plan(config.load("ablation", REPO / "params.yaml", {"folds": "1"}), four)
    one_fold, one_specs = one.folds, one.grid
    assert one_fold == [1] and {s.fold for s in one_specs} == {1}  # the paper's split
    every = plan(config.load("ablation", REPO / "params.yaml", {"folds": "all"}), four)
    all_folds, all_specs = every.folds, every.grid
    assert all_folds == [1, 2, 3, 4] and {s.fold for s in all_specs} == {1}  # the grid runs on the first fold ...
    # ... every cell on the same frames and recipe: the grid's sample in training, validation and test alike
    assert {(s.frame_stride, s.test_stride, s.weights, s.head, s.pool) for s in all_specs} == {
        (cfg.grid_frame_stride, cfg.grid_test_stride, cfg.weights, cfg.head, cfg.pool)
    }
    extractor = ab_fold_runs(all_specs, [("compact", "depth")], all_folds, cfg.frame_stride)
    # the chosen cell on every fold, on its own frames: every seed of the grid on the first fold, the first elsewhere
    seeds = cfg.seed_list()
    assert [(s.fold, s.seed) for s in extractor] == [(1, x) for x in seeds] + [(f, seeds[0]) for f in (2, 3, 4)]
    assert {(s.frame_stride, s.test_stride) for s in extractor} == {(cfg.frame_stride, 1)}


def _parameters_cell(path):
    cells = json.loads(path.read_text())["cells"]
    tagged = [c for c in cells if "parameters" in c.get("metadata", {}).get("tags", [])]
    assert len(tagged) == 1, path.name
    return ast.parse("".join(tagged[0]["source"]))


def _is_path_name(name: str) -> bool:
    return name in ("params_path", "overrides", "progress") or name.endswith(("_dir", "_csv", "_path"))


@pytest.mark.parametrize("notebook", STAGE_NOTEBOOKS, ids=lambda p: p.stem)
def test_a_stage_notebook_sets_no_param_value_only_paths(notebook):
    names = [t.id for node in _parameters_cell(notebook).body if isinstance(node, ast.Assign) for t in node.targets]
    assert "params_path" in names
    assert [n for n in names if not _is_path_name(n)] == [], f"{notebook.name}: move these into params.yaml"
    assert not set(names) & KEYS, f"{notebook.name} sets params.yaml keys"


def test_dvc_yaml_passes_the_params_file_and_folders_only():
    stages = yaml.safe_load((REPO / "dvc.yaml").read_text())["stages"]
    assert (
        stages.pop("check_params")["cmd"] == "python -m cpdyn.params_check params.yaml --out build/params_checked.txt"
    )
    for name, stage in stages.items():
        assert "${" not in stage["cmd"], name
        notebook = REPO / re.search(r"(notebooks/\S+\.ipynb)", stage["cmd"]).group(1)
        cell = {t.id for node in _parameters_cell(notebook).body if isinstance(node, ast.Assign) for t in node.targets}
        passed = re.findall(r"-p (\w+) ", stage["cmd"].split("cpdyn.notebook_run -k python3", 1)[1].split("&&")[0])
        assert "params_path" in passed and set(passed) <= cell and all(map(_is_path_name, passed)), (name, passed)
        if name != "report":
            assert name in stage["params"], f"stage {name} must list its section under params:"


def _cpdyn_calls(source: str):
    """(function, call) for every call in ``source`` of a function imported from a cpdyn module."""
    tree = ast.parse("\n".join(ln for ln in source.splitlines() if not ln.lstrip().startswith("%")))
    names, modules = {}, {}
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("cpdyn"):
            for a in node.names:
                try:
                    value = importlib.import_module(f"{node.module}.{a.name}")
                except ImportError:
                    value = getattr(importlib.import_module(node.module), a.name, None)
                if inspect.ismodule(value):
                    modules[a.asname or a.name] = value
                elif callable(value):
                    names[a.asname or a.name] = value
    for node in ast.walk(tree):
        if not isinstance(node, ast.Call):
            continue
        f = node.func
        if isinstance(f, ast.Name) and f.id in names:
            yield names[f.id], node
        elif isinstance(f, ast.Attribute) and isinstance(f.value, ast.Name) and f.value.id in modules:
            fn = getattr(modules[f.value.id], f.attr, None)
            if callable(fn):
                yield fn, node


FRONT_ENDS = [REPO / "cpdyn" / "cli.py", REPO / "cpdyn" / "stream.py"]  # they call the stages' functions too


@pytest.mark.parametrize("notebook", STAGE_NOTEBOOKS + FRONT_ENDS, ids=lambda p: p.stem)
def test_a_stage_never_falls_back_on_a_library_default_for_a_param(notebook):
    """Each cpdyn function a stage (or the command line, or the streaming predictor) calls gets every argument
    named like a params.yaml key that has a default (a library default would silently replace the study's
    value)."""
    source = (
        notebook.read_text()
        if notebook.suffix == ".py"
        else "\n".join(
            "".join(c["source"]) for c in json.loads(notebook.read_text())["cells"] if c["cell_type"] == "code"
        )
    )
    tree = ast.parse("\n".join(ln for ln in source.splitlines() if not ln.lstrip().startswith("%")))
    dict_keys = {}  # name -> keys of a dict built in the notebook (``folders = {...}``, ``folders["k"] = ...``)
    for node in ast.walk(tree):
        if isinstance(node, ast.Assign) and isinstance(node.value, ast.Dict):
            for t in node.targets:
                if isinstance(t, ast.Name):
                    dict_keys.setdefault(t.id, set()).update(k.value for k in node.value.keys if k is not None)
        elif isinstance(node, ast.Assign) and isinstance(node.targets[0], ast.Subscript):
            t = node.targets[0]
            if isinstance(t.value, ast.Name) and isinstance(t.slice, ast.Constant):
                dict_keys.setdefault(t.value.id, set()).add(t.slice.value)
    inspected = 0
    for fn, call in _cpdyn_calls(source):
        try:
            sig = inspect.signature(fn)
        except (TypeError, ValueError):
            continue
        inspected += 1
        if any(isinstance(a, ast.Starred) for a in call.args):
            continue
        bound = list(sig.parameters)[: len(call.args)] + [k.arg for k in call.keywords if k.arg]
        for k in call.keywords:
            if k.arg is None:
                assert isinstance(k.value, ast.Name) and k.value.id in dict_keys, ast.unparse(call)
                bound += sorted(dict_keys[k.value.id])
        for name, p in sig.parameters.items():
            if name in KEYS and p.default is not inspect.Parameter.empty:
                assert name in bound, f"{notebook.name}: {fn.__qualname__}(...) leaves {name} at its default"
    # every stage notebook calls its run_stage and config.load at least: a parse that found no call read nothing
    assert inspected >= 2, f"{notebook.name}: no cpdyn call was inspected"


def test_the_command_line_takes_import_options_from_params_yaml():
    from cpdyn.cli import build_parser

    sub = next(a for a in build_parser()._actions if a.dest == "command").choices["import"]
    for action in sub._actions:
        if action.dest in PARAMS["import"]:
            assert action.default is None, f"cpdyn import --{action.dest}: its default belongs in params.yaml"


def test_checkpoint_fingerprints_cover_every_module_a_stage_imports():
    from cpdyn.checkpoints import cpdyn_sources

    root = Path(__file__).resolve().parent.parent / "cpdyn"
    names = lambda module: {str(p.relative_to(root)) for p in cpdyn_sources(module)}  # noqa: E731
    ablation = names("cpdyn.ablation.train")
    assert {"ablation/grid.py", "models.py", "weights.py", "frames.py", "segmented.py", "config.py"} <= ablation
    assert "metrics.py" in ablation and "ablation/outputs.py" not in ablation  # tables cannot change a number
    # lower layers only: neither step 4 nor 5, nor the paper's LSTM (step 4's network)
    assert not {"continuous.py", "stream.py"} & ablation
    assert not {p for p in ablation if p.startswith(("evaluation/", "dynamics/", "segmentation/", "report/"))}
    lstm = names("cpdyn.dynamics.train")
    assert {"dynamics/train.py", "models.py", "dynamics/paper_lstm.py", "frames.py", "checkpoints.py"} <= lstm
    assert {"dynamics/lstm_kernel.py", "dynamics/motion.py"} <= lstm  # the fused cell; the registered networks' module
    assert not {p for p in lstm if p.startswith(("ablation/", "evaluation/"))}  # step 4 reads step 3's files
    assert cpdyn_sources("cpdyn.nope") == []


@pytest.mark.slow  # an interpreter importing torch, then a record a package edit
def test_an_edit_retrains_only_the_runs_whose_code_it_is(tmp_path, request):
    """The checkpoints' code records on a copy of the package, edit after edit: docs/architecture.md's clip_norm field
    in LstmConfig (cpdyn/sections/lstm.py) retrains nothing of step 3; an edit to the registry module's shared code
    retrains every backbone, one to a backbone's trunk function that backbone only, a new backbone nothing else;
    an edit to the other dynamics models' shared code leaves the paper's LSTM alone, one to one model's class
    retrains that model (and the one derived from it) only, one to a registry entry that entry's model only, one to
    the registry's shared code every step-4 model, one to the LSTM's code the others; and
    every record names the edited file, as a rerun says."""
    import shutil
    import subprocess
    import sys

    from cpdyn.checkpoints import RESULT_NEUTRAL, result_sources

    names = {getattr(p, "name", None) for p in result_sources("cpdyn.ablation.train")}
    assert not {"config.py", "params_schema.py", "errors.py"} & names and "models.py" in names
    assert set(RESULT_NEUTRAL) <= {p.name for p in (REPO / "cpdyn").glob("*.py")}
    backbones = ("alexnet", "vgg16", "compact")

    # one interpreter for every record (torch imported once): before each, it forgets every cpdyn module and the
    # source lines read so far, and writes no bytecode, so each record is read from the package's files as they are
    script = (
        "import importlib, json, linecache, sys\n"
        "for _ in sys.stdin:\n"
        "    for name in [m for m in sys.modules if m == 'cpdyn' or m.startswith('cpdyn.')]:\n"
        "        del sys.modules[name]\n"
        "    importlib.invalidate_caches()\n"
        "    linecache.clearcache()\n"
        "    from cpdyn.ablation import train\n"
        "    from cpdyn.dynamics import lstm_kernel, train as dynamics\n"
        f"    backbones = {{b: train._code_record(b) for b in {backbones!r}}}\n"
        "    print(json.dumps({**backbones, **dynamics.step_4_code(lstm_kernel.CELL_SOURCE)}), flush=True)\n"
    )
    copy = tmp_path / "src" / "cpdyn"
    shutil.copytree(REPO / "cpdyn", copy, ignore=shutil.ignore_patterns("__pycache__"))
    reader = subprocess.Popen(
        [sys.executable, "-B", "-c", script],
        cwd=copy.parent,
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={"PYTHONPATH": str(copy.parent), "PATH": "/usr/bin:/bin", "PYTHONDONTWRITEBYTECODE": "1"},
    )
    request.addfinalizer(reader.kill)

    def records() -> dict:
        reader.stdin.write("\n")
        reader.stdin.flush()
        line = reader.stdout.readline()
        assert line, reader.stderr.read()[-2000:]
        return json.loads(line)

    def edit(path, old, new):
        text = path.read_text()
        assert old in text, (path, old)
        path.write_text(text.replace(old, new, 1))
        return records()

    def moved(before, after) -> dict[str, set[str]]:
        """Run -> the files of its record that changed."""
        out = {}
        for run in before:
            a, b = before[run], after[run]
            files = {k for k in a.keys() | b.keys() if a.get(k) != b.get(k)}
            if files:
                out[run] = files
        return out

    before = records()
    assert "cpdyn.params_schema.head_widths" in before["compact"] and "cpdyn/models.py:compact" in before["compact"]
    field = '    sequence_batch_size: int = param(minimum=1, doc="videos per step")\n'
    after = edit(copy / "sections" / "lstm.py", field, field + "    clip_norm: float = param(minimum=0)\n")
    assert moved(before, after) == {}  # stage 3's cells and step 4's models resume
    models_py = copy / "models.py"
    before, after = after, edit(models_py, "class GarmentNet", "# shared code every network runs\nclass GarmentNet")
    assert moved(before, after) == {b: {"cpdyn/models.py"} for b in backbones}
    assert checkpoints.params_changes({"code": before["compact"]}, {"code": after["compact"]}) == [
        "cpdyn/models.py changed"
    ]
    stem = "    stem, *blocks = widths\n"
    before, after = after, edit(models_py, stem, stem + "    # an edit to the compact CNN's trunk\n")
    assert moved(before, after) == {"compact": {"cpdyn/models.py:compact"}}
    entry = 'register_backbone(Backbone("compact", '
    new_entry = 'register_backbone(Backbone("compact-xl", "xl", partial(compact_trunk, widths=(48, 64, 96, 128))))\n'
    before, after = after, edit(models_py, entry, new_entry + entry)
    assert moved(before, after) == {}  # a new backbone retrains none of the others
    motion_py = copy / "dynamics" / "motion.py"
    before, after = after, edit(motion_py, "class ", "# the models beside the LSTM\nclass ")
    assert moved(before, after) == {k: {"cpdyn/dynamics/motion.py"} for k in ("sequence", "motion", "frame")}
    gru = "class SequenceClassifier(nn.Module):\n"
    before, after = after, edit(motion_py, gru, gru + "    # the GRU's own code\n")
    assert moved(before, after) == {"sequence": {"cpdyn/dynamics/motion.py:SequenceClassifier"}}  # that model only
    base = "class MotionClassifier(nn.Module):\n"
    before, after = after, edit(motion_py, base, base + "    # the motion model's, which the readout derives\n")
    assert moved(before, after) == {k: {"cpdyn/dynamics/motion.py:MotionClassifier"} for k in ("motion", "frame")}
    registry_py = copy / "dynamics" / "registry.py"
    title = '"sequence classifier (GRU)"'
    before, after = after, edit(registry_py, title, '"sequence classifier (a GRU)"')
    assert moved(before, after) == {"sequence": {"cpdyn/dynamics/registry.py:sequence"}}  # one entry: its model
    before, after = after, edit(registry_py, "def get_model", "# every model's lookup\ndef get_model")
    assert moved(before, after) == {k: {"cpdyn/dynamics/registry.py"} for k in ("lstm", "sequence", "motion", "frame")}
    before, after = after, edit(copy / "dynamics" / "paper_lstm.py", "class ", "# the paper's LSTM\nclass ")
    assert moved(before, after) == {"lstm": {"cpdyn/dynamics/paper_lstm.py"}}
    before, after = after, edit(copy / "frames.py", "def ", "# every step reads frames\ndef ")
    assert moved(before, after) == {run: {"cpdyn/frames.py"} for run in before}


@pytest.mark.parametrize("cuda, amx, avx512_bf16", [(False, False, False), (False, True, True), (True, True, True)])
def test_the_resolved_config_is_the_same_whatever_the_cpu_reports(monkeypatch, cuda, amx, avx512_bf16):
    import torch

    here = {s: dataclasses.asdict(config.load(s, REPO / "params.yaml")) for s in ("ablation", "lstm", "continuous")}
    monkeypatch.setattr(torch.cuda, "is_available", lambda: cuda)
    monkeypatch.setattr(torch.cpu, "_is_amx_tile_supported", lambda: amx, raising=False)
    monkeypatch.setattr(torch.cpu, "_is_avx512_bf16_supported", lambda: avx512_bf16, raising=False)
    for section in ("ablation", "lstm", "continuous"):
        cfg = config.load(section, REPO / "params.yaml")
        assert cfg.precision == "fp32", section  # what runs and what the checkpoints hash
        assert dataclasses.asdict(cfg) == here[section]  # the same recipe as on this machine's CPU
    with pytest.raises(ParamError, match="precision auto was removed"):
        config.ContinuousConfig(window=3, margin=0.2, patience=3, n_boot=100, precision="auto", seed=0)


def test_the_params_check_refuses_keys_dvc_never_compares_and_unknown_sections(tmp_path):
    assert set(config.check_params(REPO / "params.yaml")) == set(config.SECTIONS)
    for section, key in (("segment", "size"), ("lstm", "nfiles"), ("report", "size")):
        path = _write(tmp_path, section, **{key: 3})
        with pytest.raises(ParamError, match=rf"key {section}\.{key}: DVC leaves params named size or nfiles"):
            config.check_params(path)
    with pytest.raises(ParamError, match="rename it segment.input_px"):
        config.check_params(_write(tmp_path, "segment", size=48))
    params = yaml.safe_load((REPO / "params.yaml").read_text())
    (tmp_path / "extra.yaml").write_text(yaml.safe_dump({**params, "segmnt": {"hue_min": 1}}))
    with pytest.raises(ParamError, match="unknown section segmnt: did you mean segment?"):
        config.check_params(tmp_path / "extra.yaml")


def test_one_window_serves_steps_4_and_5_or_the_params_check_says_which_differs(tmp_path):
    """Step 5 reads the paper's LSTM over the windows it was trained on: lstm.window and continuous.window
    must agree, before any stage runs (the params check) and when step 5 reads a step-4 model."""
    from cpdyn.evaluation.predict import check_lstm_window

    params = yaml.safe_load((REPO / "params.yaml").read_text())
    params["continuous"]["window"] = params["lstm"]["window"] + 2
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params))
    with pytest.raises(ParamError, match=r"continuous.window \(5\) differs from lstm.window \(3\)"):
        config.check_params(tmp_path / "params.yaml")
    cont = config.build("continuous", params["continuous"])
    with pytest.raises(ParamError, match=r"build/lstm/fold1/lstm_shape.pt was trained on windows of 3 frames"):
        check_lstm_window({"lstm": {"window": 3}}, cont, "build/lstm/fold1/lstm_shape.pt")
    check_lstm_window({"lstm": {"window": 5}}, cont, "build/lstm/fold1/lstm_shape.pt")  # agrees: no error


def test_no_default_of_a_params_dataclass_contradicts_params_yaml():
    """A dataclass field either has no default or params.yaml's value: a config built in code never trains
    another recipe than the study's without saying so."""
    params = yaml.safe_load((REPO / "params.yaml").read_text())
    with_default = 0
    for section, cls in config.section_classes().items():
        for f in dataclasses.fields(cls):
            if f.default is dataclasses.MISSING:
                continue
            with_default += 1
            value = params[section][f.name]
            assert f.default == value, (
                f"{cls.__name__}.{f.name} defaults to {f.default!r}; params.yaml {section}: {value!r}"
            )
    assert with_default >= 10  # SegmentConfig's thresholds are the study's, so they may stay as defaults


def _param_defaults_below_config():
    """(function, argument, default) of every cpdyn function whose argument is named like a key of params.yaml
    and has a default: a library default that could silently stand in for the study's value."""
    params = yaml.safe_load((REPO / "params.yaml").read_text())
    keys = {k for section in params.values() for k in section}
    found = []
    for path in sorted((REPO / "cpdyn").rglob("*.py")):
        module = importlib.import_module(
            ".".join(path.relative_to(REPO).with_suffix("").parts).replace(".__init__", "")
        )
        for _, fn in inspect.getmembers(module, inspect.isfunction):
            if fn.__module__ != module.__name__:
                continue
            for name, p in inspect.signature(fn).parameters.items():
                if name in keys and p.default is not inspect.Parameter.empty:
                    found.append((f"{module.__name__}.{fn.__qualname__}", name, p.default))
        if module.__name__.startswith("cpdyn.sections."):  # the schema: its defaults are params.yaml's (tested above)
            continue
        for _, cls in inspect.getmembers(module, inspect.isclass):
            if cls.__module__ != module.__name__:
                continue
            if dataclasses.is_dataclass(cls):
                defaults = {
                    f.name: f.default if f.default is not dataclasses.MISSING else f.default_factory()
                    for f in dataclasses.fields(cls)
                    if f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING
                }
            elif "__init__" in vars(cls):
                defaults = {
                    n: p.default
                    for n, p in inspect.signature(cls.__init__).parameters.items()
                    if p.default is not inspect.Parameter.empty
                }
            else:
                continue
            found += [(f"{module.__name__}.{cls.__qualname__}", n, d) for n, d in defaults.items() if n in keys]
    return found


# arguments named like a params key that are not that param: what their default means instead
NOT_THE_PARAM = {
    ("cpdyn.ablation.train.predict_frames", "batch_size"): "frames per inference pass, not the training batch",
    ("cpdyn.dynamics.feature_cache.feature_maps", "batch_size"): "frames per inference pass, not the training batch",
    ("cpdyn.ablation.train.train_one_epoch", "schedule"): "a learning-rate scheduler object; None: none",
    ("cpdyn.dynamics.motion._epoch", "optimiser"): "an optimiser object; None: evaluate only",
    ("cpdyn.dynamics.stacked._motion_epoch", "optimiser"): "an optimiser object; None: evaluate only",
    ("cpdyn.evaluation.pooling.Evaluation", "seeds"): "the seeds step 4 ran, set from its files (not lstm.seeds)",
    ("cpdyn.dynamics.feature_cache.load_extractors", "tasks"): "which tasks to load; None: every task step 3 selected",
    ("cpdyn.frames.load_videos", "val_garments"): "None: the split saved in split_csv",
    ("cpdyn.frames.video_split", "val_garments"): "None: the split saved in split_csv",
    ("cpdyn.stream.load_predictor", "precision"): "None: the continuous section's precision",
    ("cpdyn.capture_import.drop_truth.fall_curves", "weights"): "garment masses, not ablation.weights",
    ("cpdyn.capture_import.drop_truth.fall_table", "weights"): "garment masses, not ablation.weights",
    ("cpdyn.training.autocast", "device"): "the tensors' device type, not run.device",
    ("cpdyn.stream.StreamUpdate", "models"): "a frame's beliefs of step 4's other models, not lstm.models",
    ("cpdyn.synth.generate.SynthConfig", "seed"): "cpdyn synth's --seed (its own command line, not params.yaml)",
    ("cpdyn.synth.generate.SynthConfig", "catalogue"): "garments to simulate (cpdyn synth --catalogue), not import's",
}


def test_no_function_or_class_below_config_carries_a_default_for_a_param():
    """Below config, an argument or a dataclass field that carries a param's value has no default: the caller
    passes params.yaml's."""
    found = [
        (fn, arg, default) for fn, arg, default in _param_defaults_below_config() if (fn, arg) not in NOT_THE_PARAM
    ]
    assert found == []


@pytest.mark.parametrize(
    "section, key, value, near",
    [
        ("ablation", "backbones", "alexnet,resnet81", "resnet18"),
        ("ablation", "modalities", "depth,rbg", "rgb"),
        ("ablation", "tasks", "shape,wieght", "weight"),
        ("ablation", "extractors", "alexnett", "alexnet"),
        ("lstm", "models", "paper,motoin", "motion"),
    ],
)
def test_the_params_check_names_a_mistyped_list_entry_before_any_stage(tmp_path, section, key, value, near):
    from cpdyn import params_check

    path = _write(tmp_path, section, **{key: value})
    with pytest.raises(ParamError, match=rf"{section}\.{key}.*did you mean {near}\?"):
        params_check.check(path, tmp_path / "marker.txt")
    assert not (tmp_path / "marker.txt").exists()
    assert params_check.main([str(path)]) == 2  # the stage's command: one line, exit 2
    params_check.check(REPO / "params.yaml", tmp_path / "marker.txt")  # the study's own params pass
    assert (tmp_path / "marker.txt").read_text() == params_check.MARKER


def test_every_stage_paths_object_is_built_by_keyword_only():
    """The notebooks hand each stage 2-12 folders: by name, so two of them cannot be swapped unseen."""
    from cpdyn.ablation.run import AblationPaths
    from cpdyn.capture_import import ImportPaths
    from cpdyn.dynamics.run import LstmPaths
    from cpdyn.evaluation.run import ContinuousPaths
    from cpdyn.report.pages import ReportPaths
    from cpdyn.segmentation.run import SegmentPaths

    for cls in (ImportPaths, SegmentPaths, AblationPaths, LstmPaths, ContinuousPaths, ReportPaths):
        names = [f.name for f in dataclasses.fields(cls)]
        with pytest.raises(TypeError, match="positional"):
            cls(*names)
