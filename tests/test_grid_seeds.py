"""The grid's training seeds: each cell trained with several seeds that differ in initial weights and data order,
its seed mean, spread, ensemble and the interval over garments and seeds, the paired comparisons step 3 decides,
and the extractor chosen by the seeds' mean validation cross-entropy."""

from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd
import pytest
import torch
from recipes import run_spec

from cpdyn.ablation.grid import ablation_grid, choose_extractor, first_seed, fold_runs
from cpdyn.ablation.outputs import (
    extractor_seed_spread,
    grid_cells,
    grid_metrics,
    paired_difference,
    paper_table,
)
from cpdyn.ablation.train import RunResult
from cpdyn.evaluation.verdicts import noise_verdict
from cpdyn.labels import TASK_CLASSES
from cpdyn.metrics import (
    SeedGarmentDraws,
    accuracy_row,
    class_average_ci,
    confusion_from_predictions,
    percentile_interval,
    seed_garment_replicates,
)
from cpdyn.report.pages import comparison_sentence
from cpdyn.training import epoch_batches
from cpdyn.weights import build_model

SHAPES = TASK_CLASSES["shape"]
GRID_TERMS = {"weights": "none", "head": "16", "depth_input": "garment", "pool": "3", "frame_stride": 8}


def test_the_grid_trains_every_cell_with_every_seed_and_the_extractor_its_seeds_on_the_first_fold():
    grid = ablation_grid(
        backbones=["compact", "alexnet"],
        modalities=["depth", "rgb"],
        tasks=["shape", "weight"],
        networks="joint",
        fold=1,
        test_stride=4,
        seeds=(42, 43, 44),
        **GRID_TERMS,
    )
    assert len(grid) == 2 * 2 * 3
    for cell in {(s.backbone, s.modality) for s in grid}:
        assert sorted(s.seed for s in grid if (s.backbone, s.modality) == cell) == [42, 43, 44]
    assert len({s.name for s in grid}) == len(grid)  # one checkpoint per seed
    runs = fold_runs(grid, [("compact", "depth")], [1, 2, 3], 4)
    assert sorted((s.fold, s.seed) for s in runs) == [(1, 42), (1, 43), (1, 44), (2, 42), (3, 42)]
    assert [s.fold for s in first_seed(runs)] == [1, 2, 3]


def test_three_seeds_give_three_initialisations_and_three_orders_of_the_data():
    nets = [
        build_model("compact", "depth", {"shape": 5}, "none", "16", seed=s, depth_input="garment", pool="3")
        for s in (42, 43, 44, 42)
    ]
    first = [next(iter(n.state_dict().values())) for n in nets]
    assert not torch.equal(first[0], first[1]) and not torch.equal(first[1], first[2])
    assert not torch.equal(first[0], first[2]) and torch.equal(first[0], first[3])
    orders = [np.concatenate(epoch_batches(100, 10, s, 1)) for s in (42, 43, 44)]
    assert not np.array_equal(orders[0], orders[1]) and not np.array_equal(orders[1], orders[2])


def _history(val_loss: float) -> pd.DataFrame:
    return pd.DataFrame(
        {
            "epoch": [1, 2],
            "val_shape_acc": [0.1, 0.5],
            "val_shape_loss": [9.0, val_loss],
            "val_weight_acc": [0.1, 0.5],
            "val_weight_loss": [9.0, val_loss],
            "selected": [False, True],
        }
    )


def _run(backbone: str, modality: str, seed: int, predicted: list[int], val_loss: float = 1.0) -> RunResult:
    """One seed of a shape cell: 10 garments (two of each shape), 4 frames each; ``predicted``: the class
    predicted for each garment's frames (garment i is of shape i // 2)."""
    rows = []
    for g, p in enumerate(predicted):
        actual = g // 2
        probs = np.full(5, 0.1, dtype=np.float32)
        probs[p] = 0.6
        for f in range(4):
            rows.append(
                {
                    "video_id": f"{SHAPES[actual]}_{g}/move1",
                    "frame_index": f,
                    "task": "shape",
                    "actual": SHAPES[actual],
                    "predicted": SHAPES[p],
                    **{f"p_{c}": probs[i] for i, c in enumerate(SHAPES)},
                }
            )
    pred = pd.DataFrame(rows)
    spec = run_spec(backbone, modality, ("shape",), seed=seed)
    return RunResult(spec, _history(val_loss), pred, {"shape": confusion_from_predictions(pred, "shape")})


GARMENT_OF = {f"{SHAPES[g // 2]}_{g}/move1": f"garment{g}" for g in range(10)}
TRUTH = [g // 2 for g in range(10)]


def test_a_cells_mean_and_spread_are_those_of_its_seeds():
    wrong = lambda k: [(t + 1) % 5 if g < k else t for g, t in enumerate(TRUTH)]  # noqa: E731 the first k wrong
    runs = [
        _run("compact", "depth", 42, wrong(2)),
        _run("compact", "depth", 43, wrong(4)),
        _run("compact", "depth", 44, TRUTH),
    ]
    grid, _ = grid_metrics(runs, GARMENT_OF, 500, seed=0)
    m = grid["compact-depth"]["shape"]
    by_seed = [accuracy_row(r.confusion["shape"])[-1] / 100 for r in runs]  # each seed on its own
    assert m["class_avg_acc_by_seed"] == pytest.approx(by_seed, abs=1e-4) and m["seeds"] == [42, 43, 44]
    assert m["class_avg_acc"] == pytest.approx(np.mean(by_seed), abs=1e-4)
    assert m["class_avg_acc_sd"] == pytest.approx(np.std(by_seed, ddof=1), abs=1e-4)
    lo, hi = m["class_avg_ci95"]
    assert lo < m["class_avg_acc"] < hi  # garments and seeds resampled: the seeds' spread is inside
    table = paper_table(runs, "shape", grid, list(TASK_CLASSES["shape"]))
    ours = table.loc[("compact CNN (depth)", "cpdyn")]
    assert ours["Average"] == f"{100 * np.mean(by_seed):.1f} ± {100 * np.std(by_seed, ddof=1):.1f}"
    assert ours["seeds"] == "3"


def test_the_seed_ensemble_averages_the_seeds_probabilities():
    # each seed wrong on a different garment: the majority of three is right on every garment
    predicted = [[(t + 1) % 5 if g == k else t for g, t in enumerate(TRUTH)] for k in (0, 3, 6)]
    runs = [_run("compact", "depth", s, p) for s, p in zip((42, 43, 44), predicted, strict=True)]
    cells = grid_cells(runs, GARMENT_OF)
    cell = cells["compact", "depth", "shape"]
    assert cell.counts.shape == (3, 10, 5, 5) and np.all(cell.by_seed < 1)
    grid, _ = grid_metrics(runs, GARMENT_OF, 200, seed=0)
    assert grid["compact-depth"]["shape"]["ensemble_class_avg_acc"] == 1.0


def test_one_seed_gives_the_garment_bootstrap_of_one_run():
    rng = np.random.default_rng(5)
    actual = rng.integers(0, 5, 200)
    predicted = np.where(rng.random(200) < 0.5, actual, rng.integers(0, 5, 200))
    clusters = rng.integers(0, 10, 200)
    from cpdyn.metrics import garment_confusions

    counts = garment_confusions(actual, predicted, clusters, list(range(10)), 5)[None]
    draws = SeedGarmentDraws(np.zeros((300, 1), dtype=int), np.random.default_rng(9).integers(0, 10, (300, 10)))
    assert percentile_interval(seed_garment_replicates(counts, draws)) == pytest.approx(
        class_average_ci(actual, predicted, clusters, 5, 300, seed=9)
    )


def test_a_ranking_is_said_only_where_the_paired_interval_excludes_zero():
    good = [_run("resnet18", "depth", s, TRUTH) for s in (42, 43, 44)]
    bad = [_run("alexnet", "depth", s, [(t + 2) % 5 for t in TRUTH]) for s in (42, 43, 44)]
    # one seed better and one worse than the other cell: the seed means are close, the difference uncertain
    near = [
        _run("vgg16", "depth", 42, TRUTH),
        _run("vgg16", "depth", 43, [(t + 1) % 5 if g < 5 else t for g, t in enumerate(TRUTH)]),
    ]
    near.append(_run("vgg16", "depth", 44, TRUTH))
    cells = grid_cells(good + bad + near, GARMENT_OF)
    draws = SeedGarmentDraws.draw(3, 10, 1000, seed=1)
    clear = paired_difference(cells["resnet18", "depth", "shape"], cells["alexnet", "depth", "shape"], draws)
    assert clear["verdict"] == "resnet18-depth" and clear["ci95"][0] > 0 and clear["diff"] == 1.0
    unclear = paired_difference(cells["resnet18", "depth", "shape"], cells["vgg16", "depth", "shape"], draws)
    assert unclear["verdict"] == "tie" and unclear["ci95"][0] <= 0 <= unclear["ci95"][1]
    grid, decided = grid_metrics(good + bad + near, GARMENT_OF, 1000, seed=1)
    assert decided["shape"]["leader"] == "resnet18-depth"
    verdicts = {d["b"]: d["verdict"] for d in decided["shape"]["leader_vs_others"]}
    assert verdicts == {"alexnet-depth": "resnet18-depth", "vgg16-depth": "tie"}
    text = comparison_sentence("shape", decided["shape"], {c: v["shape"] for c, v in grid.items()})
    assert "it beats alexnet-depth" in text and "cannot tell it from vgg16-depth" in text  # one wording test
    assert "beats vgg16" not in text


def test_depth_against_rgb_is_decided_per_backbone():
    depth = [_run("resnet18", "depth", s, TRUTH) for s in (42, 43, 44)]
    rgb = [_run("resnet18", "rgb", s, [(t + 1) % 5 for t in TRUTH]) for s in (42, 43, 44)]
    _, decided = grid_metrics(depth + rgb, GARMENT_OF, 500, seed=0)
    (pair,) = decided["shape"]["depth_vs_rgb"]
    assert (pair["a"], pair["b"], pair["verdict"]) == ("resnet18-depth", "resnet18-rgb", "resnet18-depth")


def test_the_extractor_is_chosen_by_the_seed_mean_of_the_validation_cross_entropy():
    # compact's first seed has the best score of all, but its mean over seeds is worse than alexnet's
    results = [
        _run("compact", "depth", 42, TRUTH, val_loss=0.5),
        _run("compact", "depth", 43, TRUTH, val_loss=2.0),
        _run("compact", "depth", 44, TRUTH, val_loss=2.0),
        _run("alexnet", "depth", 42, TRUTH, val_loss=1.0),
        _run("alexnet", "depth", 43, TRUTH, val_loss=1.0),
        _run("alexnet", "depth", 44, TRUTH, val_loss=1.0),
    ]
    assert choose_extractor(results) == ("alexnet", "depth")
    assert choose_extractor(results[:1] + results[3:4]) == ("compact", "depth")  # one seed would say otherwise


def test_the_extractors_seed_spread_is_measured_on_the_first_fold_and_named_in_step_5():
    runs = [
        _run("compact", "depth", 42, TRUTH),
        _run("compact", "depth", 43, [(t + 1) % 5 if g < 2 else t for g, t in enumerate(TRUTH)]),
    ]
    other_fold = dataclasses.replace(runs[0], spec=dataclasses.replace(runs[0].spec, fold=2))
    spread = extractor_seed_spread([*runs, other_fold], fold=1)
    values = [accuracy_row(r.confusion["shape"])[-1] / 100 for r in runs]
    assert spread["shape"]["seeds"] == [42, 43]
    assert spread["shape"]["class_avg_acc_sd"] == pytest.approx(np.std(values, ddof=1), abs=1e-4)
    noise = noise_verdict({"shape_test_class_avg_seed_sd": 0.031}, 3, ["shape", "weight"])
    assert noise["extractor_seed_sd"] == {"shape": 0.031} and "step 4's training seeds (3)" in noise["included"]
    from cpdyn.evaluation.tables import noise_sentence

    # the report says what step 5's bootstrap draws: garments, each with its sequences of every seed (the seed
    # mean's interval), not the seeds themselves
    text = noise_sentence(noise)
    assert text.startswith(
        "Every interval of step 5 resamples garments, each with its sequences of every one of step 4's training "
        "seeds (3): the interval of their seed mean, with the seeds' spread shown beside it, not resampled. It "
        "leaves out the extractor's training seed"
    )
    assert "by a seed sd of 3.1 points (shape)" in text
    alone = noise_sentence(noise_verdict({}, 0, ["shape"]))
    assert alone.startswith("Every interval of step 5 resamples garments. It leaves out") and "seed sd" not in alone


def test_step_4s_seed_ensemble_averages_each_seeds_beliefs_before_the_decision():
    from cpdyn.config import ContinuousConfig
    from cpdyn.evaluation.pooling import seed_ensembles
    from cpdyn.evaluation.predict import FoldOutcome

    videos = pd.DataFrame(
        {
            "video_id": ["pant_1_move1", "shirt_1_move1"],
            "garment": ["pant_1", "shirt_1"],
            "shape": ["pant", "shirt"],
            "weight_class": ["heavy", "medium"],
        }
    )

    def belief(p_pant: float) -> np.ndarray:  # 4 frames of one belief: pant or shirt, the rest nothing
        row = np.zeros(5)
        row[0], row[1] = p_pant, 1 - p_pant
        return np.tile(row, (4, 1))

    def part(p_first: float, p_second: float) -> FoldOutcome:
        beliefs = {"pant_1_move1": belief(p_first), "shirt_1_move1": belief(p_second)}
        rows = [
            {"model": "sequence", "task": "shape", "video_id": v, "frame_index": t, **dict(zip(COLUMNS, r))}
            for v, b in beliefs.items()
            for t, r in enumerate(b)
        ]
        return FoldOutcome(
            1,
            probs={"shape": beliefs},
            sequences={"shape": videos},
            motion={"shape": {"paper": {}, "sequence": {}}},
            beliefs=pd.DataFrame(rows),
            test_videos=videos,
        )

    # seed 1 is right on the pant only (0.9, 0.9), seed 2 on the shirt only (0.2, 0.2 ... then 0.0): each seed 50 %,
    # their mean belief (0.55 pant; 0.45 -> shirt) right on both
    parts = {1: [part(0.9, 0.9)], 2: [part(0.2, 0.0)]}
    cfg = ContinuousConfig(window=3, margin=0.2, patience=3, n_boot=200, precision="fp32", seed=0)
    ensembles = seed_ensembles(parts, cfg)
    for kind in ("paper", "sequence"):
        assert ensembles["shape"][kind]["continuous_acc"] == 1.0 and ensembles["shape"][kind]["seeds"] == [1, 2]
    alone = seed_ensembles({1: parts[1]}, cfg)
    assert alone["shape"]["sequence"]["continuous_acc"] == 0.5


COLUMNS = [f"p_{c}" for c in SHAPES]
