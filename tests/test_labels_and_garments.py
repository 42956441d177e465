import numpy as np
import pytest

from cpdyn.labels import weight_class_from_grams
from cpdyn.synth.garments import DEFAULT_CATALOGUE, mesh_pattern, pattern_area_m2, pattern_polygons


@pytest.mark.parametrize(
    "grams, expected",
    [
        (1, "light"),
        (179.99, "light"),
        (180, "medium"),
        (250, "medium"),
        (300, "medium"),
        (300.01, "heavy"),
        (900, "heavy"),
    ],
)
def test_weight_class_from_grams_paper_thresholds(grams, expected):
    assert weight_class_from_grams(grams) == expected


def test_weight_class_thresholds_are_parameters():
    assert weight_class_from_grams(200, (250, 400)) == "light"
    assert weight_class_from_grams(450, (250, 400)) == "heavy"
    with pytest.raises(ValueError):
        weight_class_from_grams(200, (300, 180))
    with pytest.raises(ValueError):
        weight_class_from_grams(0)


def test_default_catalogue_mirrors_the_real_class_mix():
    expected = {
        "pant": ["medium", "heavy", "heavy", "heavy"],
        "shirt": ["medium"] * 4,
        "sweater": ["heavy"] * 4,
        "towel": ["light"] * 4,
        "tshirt": ["light", "light", "medium", "light"],
    }
    got = {}
    for g in DEFAULT_CATALOGUE:
        got.setdefault(g.shape, []).append(weight_class_from_grams(g.grams()))
    assert got == expected


def test_pattern_area_and_mesh():
    # a towel is a rectangle: its area is exact
    assert pattern_area_m2(pattern_polygons("towel")) == pytest.approx(0.48 * 0.84, rel=0.01)
    v, f = mesh_pattern(pattern_polygons("pant"), 0.02)
    assert f.max() < len(v) and f.min() >= 0
    # the legs are separate: no mesh vertex lies in the gap between them below the seat
    legs = v[v[:, 1] < -0.40]
    assert not np.any(np.abs(legs[:, 0]) < 0.02)
    # long sleeves reach further than short ones
    assert (
        np.ptp(np.concatenate(pattern_polygons("shirt"))[:, 0])
        > np.ptp(np.concatenate(pattern_polygons("tshirt"))[:, 0]) + 0.6
    )
