"""The garment-count study's pieces: its catalogue (weights that do not follow the shape), its fixed test and
validation garments and the training subsets of each k, and the trend with its interval on known points."""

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
