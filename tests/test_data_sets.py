"""Step 3 on data sets other than the bundled sample's four garments of five shapes: the folds are the garment
numbers every shape has, a garment no fold can test is named, and a shape the data lacks leaves chance and the
class averages to the shapes present."""

import json

import numpy as np
import pandas as pd
import pytest

from cpdyn import config
from cpdyn.ablation.grid import plan
from cpdyn.ablation.run import AblationPaths, run_stage
from cpdyn.errors import ParamError
from cpdyn.frames import garment_numbers
from cpdyn.report.pages import grid_text
from tests.conftest import REPO

TINY_STEP_3 = {"backbones": "compact", "extractors": "compact", "modalities": "depth", "epochs": 1, "seeds": 1}
TINY_STEP_3 |= {"grid_frame_stride": 2, "grid_epochs": 1, "frame_stride": 2, "learning_curve": "", "head": "16"}
TINY_STEP_3 |= {"batch_size": 4, "folds": "all", "val_garments": 1}


def segmented_data_set(root, garments: dict[str, list[int]], frames=6, side=32):
    """One drop a garment, as step 2 writes it (a square of garment depth, the rest background): videos.csv and
    the segmented folder."""
    rng = np.random.default_rng(0)
    seg = root / "segment"
    seg.mkdir(parents=True)
    rows = []
    for shape, numbers in garments.items():
        for n in numbers:
            vid = f"{shape}_{n}_move1"
            depth = rng.integers(800, 1600, (frames, side, side)).astype(np.uint16)
            mask = np.zeros((frames, side, side), bool)
            mask[:, 8:24, 8:24] = True
            depth[~mask] = 0
            rgb = rng.integers(0, 255, (frames, side, side, 3)).astype(np.uint8)
            np.savez(seg / f"{vid}.npz", depth=depth, rgb=rgb, mask=mask, frame=np.arange(1, frames + 1))
            weight = "light" if shape == "towel" else "heavy"
            rows.append({"video_id": vid, "garment": f"{shape}_{n}", "shape": shape, "weight_class": weight})
    pd.DataFrame(rows).to_csv(root / "videos.csv", index=False)
    return root / "videos.csv", seg


def run_step_3(root, garments):
    videos_csv, segment_dir = segmented_data_set(root, garments)
    cfg = config.load("ablation", REPO / "params.yaml", TINY_STEP_3)
    paths = AblationPaths(
        videos_csv=videos_csv,
        segment_dir=segment_dir,
        checkpoint_dir=root / "checkpoints",
        out_dir=root / "ablation",
        plots_dir=root / "plots",
        metrics_path=root / "ablation.json",
        grid_path=root / "ablation_grid.json",
    )
    return run_stage(cfg, paths, device="cpu", nproc=1, progress=False), root


@pytest.mark.parametrize(
    "garments, folds, untested",
    [
        ({"pant": [1, 2, 3], "towel": [1, 2, 3]}, [1, 2, 3], []),  # 3 garments a shape: no fold 4 to fail on
        ({"pant": [1, 2, 3, 4], "towel": [1, 2, 3]}, [1, 2, 3], ["pant_4"]),  # uneven: pant_4 named, never tested
        ({"pant": [1, 2, 3, 4, 5], "towel": [1, 2, 3, 4, 5]}, [1, 2, 3, 4, 5], []),  # 5 a shape: garment 5 tested
    ],
    ids=["three-a-shape", "uneven", "five-a-shape"],
)
def test_step_3_runs_every_fold_the_data_has_and_names_the_garments_it_cannot_test(tmp_path, garments, folds, untested):
    out, root = run_step_3(tmp_path, garments)
    assert out.folds == folds
    saved = json.loads((root / "ablation" / "folds.json").read_text())
    assert saved == {"folds": folds, "untested_garments": untested}
    for fold in folds:  # each fold tests garment `fold` of every shape, and only it
        split = pd.read_csv(root / "ablation" / f"fold{fold}" / "split.csv")
        assert sorted(split.loc[split.split == "test", "garment"]) == [f"{s}_{fold}" for s in sorted(garments)]
        assert set(untested) <= set(split.loc[split.split != "test", "garment"])
    tested = {g for r in out.extractor for g in r.predictions.video_id.str.rsplit("_move", n=1).str[0]}
    assert tested == {f"{s}_{n}" for s in garments for n in folds}  # every garment a fold can test, tested once
    grid = json.loads((root / "ablation_grid.json").read_text())
    assert grid["data"]["garments"] == {s: len(n) for s, n in garments.items()}
    # a data set of pants and towels: chance and the class averages over those two shapes, and the rest named
    assert grid["data"]["classes_present"]["shape"] == ["pant", "towel"]
    assert grid["data"]["classes_absent"]["shape"] == ["shirt", "sweater", "tshirt"]
    shape_table = pd.read_csv(root / "ablation" / "table_shape.csv")
    assert {"P", "TW"} <= set(shape_table.columns) and not {"SH", "SW", "TS"} & set(shape_table.columns)
    text = grid_text(grid)
    assert "**Shape** (chance 50 %)" in text and "The data has no shape shirt, sweater, tshirt" in text
    assert (", ".join(untested) + " train in every fold") in text if untested else "never tested" not in text


def test_folds_the_data_cannot_hold_are_refused_by_the_stage_with_the_numbers_it_has(tmp_path):
    videos_csv, _ = segmented_data_set(tmp_path, {"pant": [1, 2, 3], "towel": [1, 2, 3]})
    cfg = config.load("ablation", REPO / "params.yaml", {**TINY_STEP_3, "folds": "1,4"})
    with pytest.raises(ParamError, match=r"ablation.folds") as err:
        plan(cfg, garment_numbers(videos_csv))
    assert "pant, towel have no garment 4" in str(err.value) and "(1, 2, 3)" in str(err.value)


def test_steps_4_and_5_pool_every_fold_of_five_garments_a_shape(tmp_path):
    """Five garments of each shape: step 3 tests each in one of five folds, step 4 trains every fold's models on
    its extractor, and step 5 pools the five folds' ten unseen garments (not the four folds of the sample)."""
    from cpdyn.dynamics.run import LstmPaths, run_stage
    from cpdyn.evaluation.run import evaluate

    garments = {"pant": [1, 2, 3, 4, 5], "towel": [1, 2, 3, 4, 5]}
    _, root = run_step_3(tmp_path, garments)
    tiny = {"epochs": 1, "batch_size": 8, "sequence_epochs": 1, "seeds": 1}
    paths = LstmPaths(
        videos_csv=root / "videos.csv",
        segment_dir=root / "segment",
        ablation_dir=root / "ablation",
        checkpoint_dir=root / "checkpoints" / "lstm",
        out_dir=root / "lstm",
        plots_dir=root / "plots" / "lstm",
        metrics_path=root / "lstm.json",
    )
    cfg = config.load("lstm", REPO / "params.yaml", tiny)
    trained, metrics = run_stage(cfg, paths, device="cpu", nproc=1, fold_processes=1, progress=False)
    assert sorted(trained) == [1, 2, 3, 4, 5] and sorted(metrics) == [f"fold{k}" for k in range(1, 6)]
    continuous = config.load("continuous", REPO / "params.yaml", {"n_boot": 100})
    folders = (root / "videos.csv", root / "segment", root / "ablation", root / "lstm")
    ev = evaluate(continuous, *folders, device="cpu", progress=False)
    for task, summary in ev.metrics().items():
        assert summary["garments"] == 10 and summary["sequences"] == 10, task
        assert sorted(map(str, summary["folds"])) == [str(k) for k in range(1, 6)]
    pooled = set(ev.sequences["shape"]["video_id"].str.rsplit("_move", n=1).str[0])
    assert pooled == {f"{s}_{n}" for s, numbers in garments.items() for n in numbers}
