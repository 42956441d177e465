"""The garment-count study's pieces: its catalogue (weights that do not follow the shape), its fixed test and
validation garments and the training subsets of each k, and the trend with its interval on known points."""

from pathlib import Path

import numpy as np
import pytest

from cpdyn.garment_count.catalogue import (
    RANGES,
    draw_catalogue,
    reachable_classes,
    shape_prior_accuracy,
    weight_classes,
)
from cpdyn.garment_count.curve import curve_runs, fit_log_trend, study_split
from cpdyn.labels import DEFAULT_WEIGHT_THRESHOLDS_G as THRESHOLDS
from cpdyn.labels import SHAPES
from cpdyn.synth.garments import DEFAULT_CATALOGUE, SPEC_BOUNDS


def test_the_drawn_catalogue_spreads_each_shapes_weights_over_the_classes_its_fabric_allows():
    specs = draw_catalogue(8, seed=3, thresholds=THRESHOLDS)
    assert [s.garment_id for s in specs] == [f"{shape}_{n}" for shape in SHAPES for n in range(1, 9)]
    assert specs == draw_catalogue(8, seed=3, thresholds=THRESHOLDS) and specs != draw_catalogue(8, 4, THRESHOLDS)
    classes = weight_classes(specs, THRESHOLDS)
    for shape in SHAPES:
        own = [classes[f"{shape}_{n}"] for n in range(1, 9)]
        reachable = reachable_classes(shape, THRESHOLDS)
        assert set(own) == set(reachable), shape  # every class the fabric allows, each drawn in turn
        assert max(own.count(c) for c in reachable) - min(own.count(c) for c in reachable) <= 1, shape
    assert {"light", "heavy"} <= set(reachable_classes("pant", THRESHOLDS))
    assert {"light", "heavy"} <= set(reachable_classes("sweater", THRESHOLDS))
    for s in specs:  # physical, within the ranges and the generator's bounds, never green
        r = RANGES[s.shape]
        assert (
            r["scale"][0] <= s.scale <= r["scale"][1] and r["gsm"][0] - 0.1 <= s.areal_density_gsm <= r["gsm"][1] + 0.1
        )
        assert SPEC_BOUNDS["scale"][0] <= s.scale <= SPEC_BOUNDS["scale"][1]
        red, green, blue = s.colour_rgb
        assert not (green > red and green > blue), s.garment_id


def test_weight_does_not_follow_shape_on_the_drawn_catalogue_as_it_does_on_the_sample():
    def pairs(specs, numbers):
        classes = weight_classes(specs, THRESHOLDS)
        return [(s.shape, classes[s.garment_id]) for s in specs if s.number in numbers]

    sample = pairs(DEFAULT_CATALOGUE, {1, 2, 3, 4})
    assert shape_prior_accuracy(sample, sample) >= 0.9  # the sample: all shirts medium, sweaters heavy, towels light
    drawn = draw_catalogue(8, seed=3, thresholds=THRESHOLDS)
    train, test = pairs(drawn, {3, 4, 5, 6, 7, 8}), pairs(drawn, {1, 2})
    assert shape_prior_accuracy(train, test) <= 0.6
    assert shape_prior_accuracy([("pant", "heavy"), ("pant", "light"), ("pant", "heavy")], [("pant", "heavy")]) == 1.0


def test_the_test_garments_are_never_trained_or_validated_on_at_any_point_of_the_curve():
    numbers = {shape: list(range(1, 9)) for shape in SHAPES}
    split = study_split(numbers, test_per_shape=2, val_per_shape=1, seed=0)
    assert split == study_split(numbers, 2, 1, seed=0)
    for shape in SHAPES:
        held = set(split.test[shape]) | set(split.val[shape])
        assert len(split.test[shape]) == 2 and len(split.val[shape]) == 1 and len(held) == 3
        assert set(split.pool[shape]) == set(range(1, 9)) - held
        roles = {n: split.role(shape, n) for n in range(1, 9)}
        assert {n for n, r in roles.items() if r == "test"} == set(split.test[shape])
        assert {n for n, r in roles.items() if r == "val"} == set(split.val[shape])
        assert {n for n, r in roles.items() if r == "pool"} == set(split.pool[shape])
    runs = curve_runs(split, ks=[1, 2, 3, 5], seeds=[42, 43, 44], subset_seed=7)
    assert [(r.k, r.seed) for r in runs] == [(k, s) for k in (1, 2, 3, 5) for s in (42, 43, 44)]
    for r in runs:
        for shape, garments in r.train.items():
            assert len(garments) == r.k and set(garments) <= set(split.pool[shape])
            assert not set(garments) & (set(split.test[shape]) | set(split.val[shape]))
    ones = {r.train["pant"] for r in runs if r.k == 1}
    assert len(ones) > 1  # the runs at one k train on other garments too
    assert runs == curve_runs(split, [1, 2, 3, 5], [42, 43, 44], subset_seed=7)
    with pytest.raises(ValueError, match="from 1 to 5"):
        curve_runs(split, [6], [42], subset_seed=7)
    with pytest.raises(ValueError, match="needs 2 test, 1 validation and at least one training garment"):
        study_split({"pant": [1, 2, 3]}, 2, 1, seed=0)


def test_the_trend_and_its_interval_come_out_of_known_points():
    rng = np.random.default_rng(0)
    k = np.repeat([1, 2, 3, 5], 6)
    a, b = 0.35, 0.12  # reaches 70 % at k = exp((0.70 - 0.35) / 0.12) = 18.5
    acc = a + b * np.log(k) + rng.normal(0, 0.01, len(k))
    fit = fit_log_trend(k, acc, target=0.7, n_boot=500, seed=1, k_max=1000)
    assert abs(fit["a"] - a) < 0.02 and abs(fit["b"] - b) < 0.02
    assert fit["a_ci95"][0] < a < fit["a_ci95"][1] and fit["b_ci95"][0] < b < fit["b_ci95"][1]
    assert fit["told"] and fit["k_target_ci95"][0] < np.exp((0.7 - a) / b) < fit["k_target_ci95"][1]
    assert abs(fit["k_target"] - np.exp((0.7 - a) / b)) < 4
    assert fit == fit_log_trend(k, acc, target=0.7, n_boot=500, seed=1, k_max=1000)  # seeded
    flat = 0.4 + rng.normal(0, 0.03, len(k))  # no growth: the data cannot tell when 70 % would be reached
    none = fit_log_trend(k, flat, target=0.7, n_boot=500, seed=1, k_max=1000)
    assert not none["told"] and none["k_target_ci95"][1] is None
    noisy = fit_log_trend(
        k, a + b * np.log(k) + rng.normal(0, 0.15, len(k)), target=0.7, n_boot=500, seed=1, k_max=1000
    )
    wide = noisy["k_target_ci95"]
    assert wide[1] is None or wide[1] - wide[0] > fit["k_target_ci95"][1] - fit["k_target_ci95"][0]
    with pytest.raises(ValueError, match="two values of k"):
        fit_log_trend([2, 2], [0.3, 0.4], target=0.7, n_boot=10, seed=0, k_max=100)


def test_the_trend_over_test_sequences_resamples_the_garments_and_each_k_holds_its_runs_spread():
    """Per-sequence outcomes of known runs: the fit is the fit of the runs' accuracies, its interval, which also
    draws the test garments, is wider than the runs' alone where the garments differ, and each k's summary has
    the mean and standard deviation of its runs and a garments' interval around the mean."""
    from cpdyn.garment_count.curve import point_summary

    rng = np.random.default_rng(3)
    k = np.repeat([1, 2, 4, 8], 3)
    garments = np.repeat(np.arange(10), 5)  # 10 test garments, 5 sequences each
    ease = np.repeat(rng.uniform(-0.25, 0.25, 10), 5)  # some garments are easier than others for every run
    p = np.clip(0.3 + 0.1 * np.log(k)[:, None] + ease[None, :], 0, 1)
    correct = (rng.random(p.shape) < p).astype(float)  # [runs, sequences]
    runs_only = fit_log_trend(k, correct.mean(1), target=0.7, n_boot=400, seed=0, k_max=1000)
    both = fit_log_trend(k, correct, garments=garments, target=0.7, n_boot=400, seed=0, k_max=1000)
    assert (both["a"], both["b"]) == (runs_only["a"], runs_only["b"]) and both["resamples_garments"]
    assert both["b_ci95"][0] < 0.1 < both["b_ci95"][1]
    widths = [f["a_ci95"][1] - f["a_ci95"][0] for f in (both, runs_only)]
    assert widths[0] > 1.5 * widths[1]  # the garments' sampling is in the interval
    band = both["band"]
    assert all(lo <= fit <= hi for lo, fit, hi in zip(band["lo"], band["fit"], band["hi"], strict=True))
    with pytest.raises(ValueError, match="garment"):
        fit_log_trend(k, correct, target=0.7, n_boot=10, seed=0, k_max=100)
    summary = point_summary(k, correct, garments, n_boot=400, seed=0)
    assert [s["k"] for s in summary] == [1, 2, 4, 8] and all(s["runs"] == 3 for s in summary)
    for s, level in zip(summary, [1, 2, 4, 8], strict=True):
        acc = correct[k == level].mean(1)
        assert s["mean"] == round(acc.mean(), 4) and s["sd"] == round(acc.std(ddof=1), 4)
        assert s["ci95"][0] <= s["mean"] <= s["ci95"][1] and s["ci95"][1] - s["ci95"][0] > 0.05


def test_the_study_pipelines_stages_list_every_cpdyn_module_they_run():
    import yaml

    from tests.test_stage_deps import REPO, _closure, _imports, _notebook_source, section_deps

    study = yaml.safe_load((REPO / "studies/garment_count/dvc.yaml").read_text())["stages"]
    main = yaml.safe_load((REPO / "dvc.yaml").read_text())["stages"]
    for name, stage in study.items():
        assert stage["wdir"] == "../..", name  # paths are the repository's, as in dvc.yaml
        deps = [str(d) for d in stage["deps"]]
        notebooks = [REPO / d for d in deps if d.endswith(".ipynb")]
        if notebooks:
            needed = _closure(set().union(*(_imports(_notebook_source(nb)) for nb in notebooks)))
            if name in main:  # a default stage's notebook: the same code deps as there
                assert [d for d in deps if d.startswith("cpdyn")] == [
                    str(d) for d in main[name]["deps"] if d.startswith("cpdyn")
                ]
        else:
            (module,) = [w for w in stage["cmd"].split() if w.startswith("cpdyn.")]
            needed = _closure({module})
        needed = {p for p in needed if p.name != "__init__.py" or p.stat().st_size > 0} | section_deps(stage)
        declared = [Path(d) for d in deps if d.startswith("cpdyn")]
        missing = sorted(str(p) for p in needed if not any(p == d or d in p.parents for d in declared))
        assert not missing, f"studies/garment_count/dvc.yaml stage {name}: add {missing} to its deps"
        unused = sorted(str(d) for d in declared if d.suffix == ".py" and d not in needed)
        assert not unused, f"studies/garment_count/dvc.yaml stage {name}: {unused} are not imported"


@pytest.mark.slow  # simulates 20 tiny drops, steps 1 and 2's notebooks, then 2 runs of the curve
def test_the_study_pipeline_generates_its_garments_once_and_fits_the_curve_on_unseen_ones(tmp_path):
    """``dvc repro studies/garment_count/dvc.yaml`` on a tiny study (4 garments a shape, one 6-frame drop each,
    k = 1 and 2, one seed, the default recipe on the tiny profile): the captures carry the drawn catalogue, step 1
    imports every drop with its drawn weight class, step 2 segments them, the curve trains both runs on their own
    garments and never on a test or validation garment, and reports each k and the trend for both tasks and both
    measures; a second repro runs nothing (DVC keeps the generated data)."""
    import json
    import shutil

    import pandas as pd
    import yaml

    from tests.tiny_project import REPO, TINY, run

    work = tmp_path / "project"
    work.mkdir()
    for item in ("cpdyn", "notebooks", "docs", "studies"):
        shutil.copytree(REPO / item, work / item, ignore=shutil.ignore_patterns("__pycache__", "build", "reports"))
    recipe = yaml.safe_load((REPO / "params.yaml").read_text())
    for section in ("ablation", "lstm"):
        recipe[section].update(TINY[section])
    (work / "params.yaml").write_text(yaml.safe_dump(recipe, sort_keys=False))
    params_path = work / "studies/garment_count/params.yaml"
    params = yaml.safe_load(params_path.read_text())
    params["catalogue"].update(per_shape=4, drops=1, frames=6, width=32, height=24)
    params["curve"].update(test_per_shape=1, val_per_shape=1, ks="1,2", seeds="42", n_boot=100)
    params["segment"]["input_px"] = 24
    params_path.write_text(yaml.safe_dump(params, sort_keys=False))
    for cmd in (["git", "init", "-q"], ["dvc", "init", "-q"], ["dvc", "config", "core.analytics", "false"]):
        assert run(cmd, work).returncode == 0
    done = run(["dvc", "repro", "studies/garment_count/dvc.yaml"], work, timeout=900)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    study = work / "studies/garment_count"
    drawn = pd.read_csv(study / "build/captures/catalogue.csv").set_index("garment")["weight_class"]
    videos = pd.read_csv(study / "build/import/videos.csv")
    assert len(videos) == 20 and set(videos["garment"]) == set(drawn.index)
    assert (videos.set_index("garment")["weight_class"] == drawn[videos["garment"]].to_numpy()).all()
    assert len(set(videos.loc[videos["shape"] == "pant", "weight_class"])) > 1  # weight does not follow shape
    assert json.loads((study / "reports/metrics/segment.json").read_text())["videos"] == 20

    roles = pd.read_csv(study / "build/curve/split.csv").set_index("garment")["role"]
    assert roles.value_counts().to_dict() == {"test": 5, "val": 5, "pool": 10}
    for k in (1, 2):
        split = pd.read_csv(study / f"build/checkpoints/curve/k{k}-seed42/split.csv")
        split = split.merge(videos[["video_id", "garment"]])
        used = split.groupby("split")["garment"].apply(set)
        assert used["test"] == set(roles[roles == "test"].index) and used["val"] == set(roles[roles == "val"].index)
        assert len(used["train"]) == 5 * k and used["train"] <= set(roles[roles == "pool"].index)
    metrics = json.loads((study / "reports/metrics/curve.json").read_text())
    for task in ("shape", "weight"):
        for measure in ("frame_acc", "continuous"):
            m = metrics["curve"][task][measure]
            assert [p["k"] for p in m["points"]] == [1, 2]
            assert all(0 <= p["mean"] <= 1 and p["ci95"][0] <= p["mean"] <= p["ci95"][1] for p in m["points"])
            assert m["trend"]["runs"] == 2 and m["trend"]["resamples_garments"]
    outcomes = pd.read_csv(study / "build/curve/outcomes.csv")
    assert set(outcomes["garment"]) == set(roles[roles == "test"].index)  # tested on the test garments only
    assert 0 <= metrics["baselines"]["weight"]["shape_prior"] <= 1
    html = (study / "reports/curve.html").read_text()
    assert "data:image/png;base64" in html and "Traceback" not in html
    again = run(["dvc", "repro", "studies/garment_count/dvc.yaml"], work, timeout=600)
    assert again.returncode == 0 and "Running stage" not in again.stdout, again.stdout[-2000:]


def test_the_curves_recipe_is_the_default_pipelines_extractor_and_dynamics_model():
    """``curve.extractor`` on ``ablation:``'s extractor terms (its frame stride, the backbone's own rate, one network
    per task set of ``ablation.networks``) and ``curve.dynamics`` on its registry entry's ``lstm:`` terms."""
    import dataclasses

    from cpdyn import config
    from cpdyn.errors import ParamError
    from cpdyn.garment_count.points import default_recipe
    from tests.test_stage_deps import REPO

    ablation, lstm = config.load("ablation", REPO / "params.yaml"), config.load("lstm", REPO / "params.yaml")
    recipe = default_recipe("alexnet-depth", "sequence", ablation, lstm)
    (cell,) = recipe.cells
    assert (cell.backbone, cell.modality, cell.tasks) == ("alexnet", "depth", ("shape", "weight"))
    assert cell.frame_stride == ablation.frame_stride and cell.test_stride == 1
    assert recipe.train.lr == 0.0001 and recipe.train.epochs == ablation.epochs  # AlexNet's own rate
    assert recipe.dynamics_args == {
        "hidden": lstm.sequence_hidden, "epochs": lstm.sequence_epochs, "lr": lstm.sequence_lr,
        "batch_size": lstm.sequence_batch_size,
    }  # fmt: skip
    separate = default_recipe("compact-depth", "sequence", dataclasses.replace(ablation, networks="separate"), lstm)
    assert [c.tasks for c in separate.cells] == [("shape",), ("weight",)] and separate.train.lr == ablation.lr
    with pytest.raises(ParamError, match="curve.extractor"):
        default_recipe("best", "sequence", ablation, lstm)
    with pytest.raises(ParamError, match="curve.dynamics"):
        default_recipe("compact-depth", "paper", ablation, lstm)
