"""dvc.yaml lists, for every stage, every cpdyn module its notebook imports, directly or through other
cpdyn modules, so that ``dvc status`` never calls a stage up to date after an edit to code it runs."""

import ast
import json
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]


def _module_path(name: str) -> Path | None:
    rel = Path(*name.split("."))
    for candidate in (REPO / rel.with_suffix(".py"), REPO / rel / "__init__.py"):
        if candidate.is_file():
            return candidate
    return None


def _runtime_nodes(tree: ast.AST):
    """Every node of ``tree`` but those under ``if TYPE_CHECKING:`` (imports for annotations, never run)."""
    todo = [tree]
    while todo:
        node = todo.pop()
        yield node
        if isinstance(node, ast.If) and getattr(node.test, "id", getattr(node.test, "attr", None)) == "TYPE_CHECKING":
            todo += node.orelse
            continue
        todo += list(ast.iter_child_nodes(node))


def _direct_imports(source: str) -> set[str]:
    """The modules ``source`` names in its import statements, as written."""
    found = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            found |= {node.module} | {f"{node.module}.{a.name}" for a in node.names}
    return found


def _imports(source: str) -> set[str]:
    """cpdyn modules named by the imports in ``source`` (at any depth: function-level imports count); a section's
    class imported from ``cpdyn.config`` (``from cpdyn.config import AblationConfig``) names its section module,
    which config imports by name."""
    from cpdyn.config import section_modules

    sections = section_modules()
    found = set()
    for node in _runtime_nodes(ast.parse(source)):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.split(".")[0] == "cpdyn"}
        elif (
            isinstance(node, ast.ImportFrom)
            and node.module
            and node.module.split(".")[0] == "cpdyn"
            and node.level == 0
        ):
            found.add(node.module)
            found |= {f"{node.module}.{a.name}" for a in node.names if _module_path(f"{node.module}.{a.name}")}
            if node.module == "cpdyn.config":
                found |= {sections[a.name] for a in node.names if a.name in sections}
    return {m for m in found if _module_path(m) and m != "cpdyn"}


def _closure(modules: set[str]) -> set[Path]:
    from cpdyn.dynamics import registry

    seen: set[str] = set()
    todo = list(modules)
    while todo:
        m = todo.pop()
        if m in seen:
            continue
        seen.add(m)
        todo += list(_imports(_module_path(m).read_text()) - seen)
        if m == registry.LOADER:  # it builds every registered network, each imported by its "module:Class" name
            todo += [n for n in registry.network_modules() if n not in seen]
        parts = m.split(".")  # importing cpdyn.synth.cloth runs cpdyn/synth/__init__.py too
        todo += [".".join(parts[:k]) for k in range(2, len(parts)) if ".".join(parts[:k]) not in seen]
    return {_module_path(m).relative_to(REPO) for m in seen}


def _notebook_source(path: Path) -> str:
    cells = json.loads(path.read_text())["cells"]
    lines = []
    for c in cells:
        if c["cell_type"] == "code":
            lines += [ln for ln in "".join(c["source"]).splitlines() if not ln.lstrip().startswith(("%", "!"))]
    return "\n".join(lines)


STAGES = yaml.safe_load((REPO / "dvc.yaml").read_text())["stages"]


def _params_sections(stage: dict) -> set[str]:
    """The params.yaml sections a stage reads (its ``params:``: a section, or a key of one)."""
    from cpdyn.config import SECTIONS

    out = set()
    for entry in stage.get("params", []):
        if isinstance(entry, dict) and None in entry.values():  # a whole params file: every section
            return set(SECTIONS)
        keys = [entry] if isinstance(entry, str) else [k for v in entry.values() for k in v]
        out |= {str(k).split(".")[0] for k in keys}
    return out


def section_deps(stage: dict) -> set[Path]:
    """The ``cpdyn/sections`` modules of the sections a stage reads: what ``config.load`` imports for it."""
    from cpdyn.config import SECTIONS

    return {_module_path(SECTIONS[s][0]).relative_to(REPO) for s in _params_sections(stage) if s in SECTIONS}


@pytest.mark.parametrize("stage", sorted(s for s in STAGES if s != "check_params"))
def test_stage_deps_list_every_cpdyn_module_it_runs(stage):
    deps = [str(d) for d in STAGES[stage]["deps"]]
    notebooks = [REPO / d for d in deps if d.startswith("notebooks/") and d.endswith(".ipynb")]
    assert notebooks, f"stage {stage} has no notebook among its deps"
    needed = _closure(set().union(*(_imports(_notebook_source(nb)) for nb in notebooks)))
    needed = {p for p in needed if p.name != "__init__.py" or p.stat().st_size > 0} | section_deps(STAGES[stage])
    declared = [Path(d) for d in deps if d.startswith("cpdyn")]
    covered = lambda p: any(p == d or d in p.parents for d in declared)  # noqa: E731
    missing = sorted(str(p) for p in needed if not covered(p))
    assert not missing, f"dvc.yaml stage {stage}: add {missing} to its deps"
    unused = sorted(str(d) for d in declared if d.suffix == ".py" and d not in needed)
    assert not unused, f"dvc.yaml stage {stage}: {unused} are deps but the stage does not import them"


def test_the_params_check_runs_first_on_every_repro_and_every_stage_comes_after_it():
    check = STAGES["check_params"]
    # it reruns when params.yaml's bytes change (not always: dvc status is clean after a complete repro)
    assert "always_changed" not in check and "params.yaml" in check["deps"]
    assert "python -m cpdyn.params_check params.yaml" in check["cmd"]
    # the checker's code deps: what cpdyn.params_check imports (config, and step 3's plan for the lists), and every
    # section's module (it reads every section)
    needed = _closure({"cpdyn.params_check"}) | section_deps({"params": [{"params.yaml": None}]})
    needed = {p for p in needed if p.name != "__init__.py" or p.stat().st_size > 0}
    declared = [Path(d) for d in check["deps"] if d.startswith("cpdyn")]
    missing = sorted(str(p) for p in needed if not any(p == d or d in p.parents for d in declared))
    assert not missing, f"check_params: add {missing} to its deps"
    unused = sorted(str(d) for d in declared if d.suffix == ".py" and d not in needed)
    assert not unused, f"check_params: {unused} are deps but the check does not import them"
    assert "cpdyn/continuous.py" not in check["deps"]  # step 5's code is no part of the check
    (marker,) = [next(iter(o)) if isinstance(o, dict) else o for o in check["outs"]]
    assert marker in STAGES["import"]["deps"]  # import, and so every stage after it, waits for the check


def _stages_reached(path: str) -> set[str]:
    """The stages whose deps in dvc.yaml hold ``path`` (a file, or a folder above it)."""
    return {
        name
        for name, stage in STAGES.items()
        if any(path == str(d) or path.startswith(str(d).rstrip("/") + "/") for d in stage["deps"])
    }


def test_an_edit_to_one_step_reaches_its_own_stage_and_the_stages_that_import_it_only():
    # step 5's algorithms: step 5 and the report, not the steps before them
    assert _stages_reached("cpdyn/continuous.py") == {"continuous", "report"}
    assert _stages_reached("cpdyn/evaluation/pooling.py") == {"continuous"}  # the report reads its files, not its code
    # step 2 leaves step 1 alone
    for module in ("masks", "run", "figures"):
        reached = _stages_reached(f"cpdyn/segmentation/{module}.py")
        assert "import" not in reached and "ablation" not in reached and "segment" in reached, (module, reached)
    # step 4 leaves step 3 alone
    for module in ("train", "motion", "run", "feature_cache", "registry"):
        reached = _stages_reached(f"cpdyn/dynamics/{module}.py")
        assert not {"import", "segment", "ablation"} & reached and "lstm" in reached, (module, reached)
    # the registry also reaches the params check (it checks lstm.models), which writes the same marker again:
    # import and the stages after it see an unchanged dep
    assert _stages_reached("cpdyn/dynamics/registry.py") == {"check_params", "lstm", "continuous", "report"}
    # step 3 leaves step 4 alone, except for the code step 4 runs itself (the extractor's network)
    assert "lstm" not in _stages_reached("cpdyn/ablation/train.py")
    # the figures every step draws with import no step
    assert _imports((REPO / "cpdyn/figures.py").read_text()) == set()


def _import_graph() -> dict[str, set[str]]:
    graph = {}
    for path in sorted((REPO / "cpdyn").rglob("*.py")):
        name = ".".join(path.relative_to(REPO).with_suffix("").parts).removesuffix(".__init__")
        graph[name] = _imports(path.read_text()) - {name}
    return graph


def test_cpdyn_imports_form_no_cycle_a_package_aside():
    """Layers point one way: no chain of imports (function-level ones too) leads from a module back to itself,
    except a package's ``__init__`` re-exporting the modules below it."""
    graph = _import_graph()
    for module in graph:
        graph[module] = {m for m in graph[module] if not module.startswith(m + ".")}  # a module's own package
    state: dict[str, int] = {}

    def visit(m, chain):
        state[m] = 1
        for n in sorted(graph.get(m, ())):
            if state.get(n) == 1:
                raise AssertionError("import cycle: " + " -> ".join(chain[chain.index(n) :] + [n]))
            if n not in state:
                visit(n, chain + [n])
        state[m] = 2

    for module in sorted(graph):
        if module not in state:
            visit(module, [module])


def test_a_new_key_of_one_params_section_reruns_only_the_stages_that_read_that_section():
    """Each section's dataclass is its own module (``cpdyn/sections``), which config imports by name: an edit to it
    (a new key) reaches the params check and the stages whose ``params:`` read that section, and no other stage."""
    from cpdyn.config import SECTIONS

    assert _imports((REPO / "cpdyn/config.py").read_text()) == {"cpdyn.errors", "cpdyn.params_schema"}
    for path in [*(REPO / "cpdyn").rglob("*.py"), *(REPO / "notebooks").glob("*.ipynb")]:  # one import path: config.X
        source = _notebook_source(path) if path.suffix == ".ipynb" else path.read_text()
        assert not any(m.startswith("cpdyn.sections") for m in _direct_imports(source)), path
    for section, (module, _) in SECTIONS.items():
        path = str(_module_path(module).relative_to(REPO))
        readers = {name for name, stage in STAGES.items() if section in _params_sections(stage)}
        assert readers, section
        assert _stages_reached(path) == readers | {"check_params"}, (section, _stages_reached(path), readers)
    # the report shows every param (its params: is the whole file), so it reruns for any section, cheaply
    assert _stages_reached("cpdyn/sections/continuous.py") == {"check_params", "continuous", "report"}
    assert not {"import", "segment", "ablation", "lstm"} & _stages_reached("cpdyn/sections/report.py")


def test_the_report_reruns_for_no_training_or_model_code():
    """The report reads step 3's and step 5's results and draws them: an edit to training or model code reruns the
    stages that run it, not the report (its notebook imports the figures and tables, never the packages' training)."""
    for path in ("cpdyn/ablation/train.py", "cpdyn/ablation/grid.py", "cpdyn/dynamics/train.py", "cpdyn/models.py"):
        reached = _stages_reached(path)
        assert "report" not in reached and reached, path
    assert "report" not in _stages_reached("cpdyn/evaluation/predict.py")
    assert "report" in _stages_reached("cpdyn/spread.py") and "ablation" in _stages_reached("cpdyn/spread.py")
