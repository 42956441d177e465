import pandas as pd
import pytest

from cpdyn.errors import ParamError
from cpdyn.labels import SHAPES
from cpdyn.splits import leave_one_garment_out


def _videos(drops=5, garments=(1, 2, 3, 4)):
    return pd.DataFrame(
        [
            {"video_id": f"{s}_{n}_move{k}", "garment": f"{s}_{n}"}
            for s in SHAPES
            for n in garments
            for k in range(1, drops + 1)
        ]
    )


def test_fold_1_holds_out_garment_1_of_every_shape_and_validates_on_garment_2():
    v = _videos()
    split = leave_one_garment_out(v, fold=1, val_garments=1)
    assert set(v.garment[split == "test"]) == {f"{s}_1" for s in SHAPES}
    # validation holds out whole garments, one of every shape: no drop of a validation garment trains
    assert set(v.garment[split == "val"]) == {f"{s}_2" for s in SHAPES}
    assert set(v.garment[split == "train"]) == {f"{s}_{n}" for s in SHAPES for n in (3, 4)}
    assert not set(v.garment[split == "val"]) & set(v.garment[split == "train"])


def test_every_fold_validates_on_the_next_garments_wrapping_round():
    v = _videos()
    for fold, val in ((1, {2}), (2, {3}), (3, {4}), (4, {1})):
        split = leave_one_garment_out(v, fold=fold, val_garments=1)
        assert set(v.garment[split == "test"]) == {f"{s}_{fold}" for s in SHAPES}
        assert set(v.garment[split == "val"]) == {f"{s}_{n}" for s in SHAPES for n in val}
        assert split.equals(leave_one_garment_out(v, fold=fold, val_garments=1))
    two = leave_one_garment_out(v, fold=3, val_garments=2)
    assert set(v.garment[two == "val"]) == {f"{s}_{n}" for s in SHAPES for n in (4, 1)}
    assert set(v.garment[two == "train"]) == {f"{s}_2" for s in SHAPES}
    none = leave_one_garment_out(v, fold=1, val_garments=0)
    assert (none == "val").sum() == 0 and set(v.garment[none == "train"]) == {
        f"{s}_{n}" for s in SHAPES for n in (2, 3, 4)
    }
    with pytest.raises(ValueError, match="fold 5"):
        leave_one_garment_out(v, fold=5, val_garments=1)


def test_a_shape_left_with_no_training_garment_is_a_named_error():
    v = _videos(garments=(1, 2))
    with pytest.raises(
        ParamError, match=r"fold 1: \w+ has 1 garment\(s\) besides its test garment.*lower ablation.val_garments"
    ):
        leave_one_garment_out(v, fold=1, val_garments=1)
