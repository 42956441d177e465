import pandas as pd
import pytest

from cpdyn.labels import SHAPES
from cpdyn.splits import leave_one_garment_out


def _videos(drops=5):
    return pd.DataFrame(
        [
            {"video_id": f"{s}_{n}_move{k}", "garment": f"{s}_{n}"}
            for s in SHAPES
            for n in (1, 2, 3, 4)
            for k in range(1, drops + 1)
        ]
    )


def test_fold_1_holds_out_garment_1_of_every_shape():
    v = _videos()
    split = leave_one_garment_out(v, fold=1)
    test = set(v.garment[split == "test"])
    assert test == {f"{s}_1" for s in SHAPES}
    train_val = v[split != "test"]
    assert set(train_val.garment) == {f"{s}_{n}" for s in SHAPES for n in (2, 3, 4)}
    # 20% of each training garment's videos go to validation
    assert (v[split == "val"].groupby("garment").size() == 1).all()
    assert len(v[split == "val"].garment.unique()) == 15


def test_every_fold_and_determinism():
    v = _videos()
    for fold in (1, 2, 3, 4):
        split = leave_one_garment_out(v, fold=fold, seed=7)
        assert set(v.garment[split == "test"]) == {f"{s}_{fold}" for s in SHAPES}
        assert split.equals(leave_one_garment_out(v, fold=fold, seed=7))
    with pytest.raises(ValueError, match="fold 5"):
        leave_one_garment_out(v, fold=5)
