"""Capture import: both layouts, labels, and every bad-input case (raw data never modified)."""

import shutil

import cv2
import numpy as np
import pandas as pd
import pytest

from cpdyn.capture_import import CaptureImportError
from cpdyn.cli import main as cli_main
from tests.conftest import make_raw_capture, make_release, tree_digest
from tests.importing import run_import


def test_raw_layout_manifest(raw_capture, tmp_path):
    before = tree_digest(raw_capture)
    res = run_import(raw_capture, tmp_path / "out", progress=False)
    m = pd.read_csv(tmp_path / "out" / "manifest.csv")
    assert res.layout == "raw" and len(m) == 10
    assert set(m.columns) >= {
        "video_id",
        "garment",
        "shape",
        "weight_class",
        "grams",
        "drop",
        "frame",
        "timestamp_s",
        "rgb_path",
        "depth_path",
    }
    towel = m[m.garment == "towel_1"]
    assert (towel.weight_class == "light").all() and (towel.grams == 150).all()
    assert (m[m.garment == "pant_1"].weight_class == "heavy").all()
    assert towel.timestamp_s.tolist() == pytest.approx([0, 1 / 30, 2 / 30, 3 / 30, 4 / 30], abs=1e-6)
    v = pd.read_csv(tmp_path / "out" / "videos.csv")
    assert v.set_index("video_id").loc["pant_1_move1", "frames"] == 5
    assert tree_digest(raw_capture) == before


def test_release_layout_with_csvs(release, tmp_path):
    res = run_import(release, tmp_path / "out", progress=False)
    m = res.manifest
    assert res.layout == "release"
    assert set(m.video_id) == {"pant_1_move1", "towel_2_move1"}
    assert (m[m.garment == "pant_1"].weight_class == "medium").all()
    assert (m[m.garment == "towel_2"].weight_class == "light").all()
    assert (m.depth_bits == 8).all() and (m.width == 640).all() and (m.height == 480).all()
    assert "LOOD_25_full.csv" in res.summary["label_source"]


def test_release_16_bit_depth_is_recorded(tmp_path):
    root = make_release(tmp_path / "r16", depth_bits=16)
    assert (run_import(root, tmp_path / "out", progress=False).manifest.depth_bits == 16).all()


def test_original_repository_layout_just_works(tmp_path):
    root = make_release(tmp_path / "cp-dynamics", original_repo=True)
    res = run_import(root, tmp_path / "out", progress=False)
    assert res.layout == "release" and len(res.manifest) == 8
    assert "csv_clothes" in res.summary["label_source"]
    assert (res.manifest.weight_class != "unknown").all()


def test_release_without_csvs_parses_names_and_says_weight_unknown(tmp_path):
    root = make_release(tmp_path / "r", with_csv=False)
    res = run_import(root, tmp_path / "out", progress=False)
    assert (res.manifest.weight_class == "unknown").all()
    assert res.summary["garments_without_weight"] == ["pant_1", "towel_2"]
    cat = tmp_path / "catalogue.csv"
    pd.DataFrame({"garment": ["pant_1", "towel_2"], "grams": [250, 120]}).to_csv(cat, index=False)
    res = run_import(root, tmp_path / "out2", catalogue=cat, progress=False)
    assert res.manifest.groupby("garment").weight_class.first().to_dict() == {"pant_1": "medium", "towel_2": "light"}


# ----------------------------------------------------------------- bad input


def _depth(root, garment="towel_1", frame=3):
    return root / garment / "move1" / "depth" / f"{frame:03d}.png"


def _truncate(root):
    p = _depth(root)
    p.write_bytes(p.read_bytes()[:200])
    return p


def _corrupt(root):
    p = root / "towel_1" / "move1" / "rgb" / "002.png"
    data = bytearray(p.read_bytes())
    data[40:80] = b"\x00" * 40
    p.write_bytes(bytes(data))
    return p


def _remove_rgb(root):
    p = root / "towel_1" / "move1" / "rgb" / "004.png"
    p.unlink()
    return _depth(root, frame=4)


def _remove_depth(root):
    p = _depth(root, frame=2)
    p.unlink()
    return root / "towel_1" / "move1" / "rgb" / "002.png"


def _gap(root):
    for sub in ("rgb", "depth", "mask"):
        (root / "towel_1" / "move1" / sub / "003.png").unlink()
    return root / "towel_1" / "move1" / "depth"


def _duplicate(root):
    src = _depth(root, frame=2)
    dup = src.with_name("0002.png")
    shutil.copy(src, dup)
    return dup


def _resolution(root):
    p = _depth(root)
    cv2.imwrite(str(p), np.full((30, 40), 1000, np.uint16))
    return p


def _eight_bit(root):
    p = _depth(root)
    cv2.imwrite(str(p), np.full((60, 80), 100, np.uint8))
    return p


def _all_zero(root):
    p = _depth(root)
    cv2.imwrite(str(p), np.zeros((60, 80), np.uint16))
    return p


def _unknown_shape(root):
    shutil.move(str(root / "towel_1"), str(root / "scarf_1"))
    return root / "scarf_1" / "move1"


def _conflicting_weights(root):
    cat = root / "catalogue.csv"
    table = pd.read_csv(cat)
    table = pd.concat([table, pd.DataFrame([{"garment": "towel_1", "shape": "towel", "number": 1, "grams": 400.0}])])
    table.to_csv(cat, index=False)
    return cat


def _short_video(root):
    for f in (3, 4, 5):
        for sub in ("rgb", "depth", "mask"):
            (root / "pant_1" / "move1" / sub / f"{f:03d}.png").unlink()
    return root / "pant_1" / "move1" / "depth"


def _mask_only(root):
    for sub in ("rgb", "depth"):
        (root / "towel_1" / "move1" / sub / "004.png").unlink()
    return root / "towel_1" / "move1" / "mask" / "004.png"


def _misnamed_folder(root):
    shutil.move(str(root / "towel_1"), str(root / "Towel-1"))
    return root / "Towel-1"


BAD = {
    "truncated png": (_truncate, "truncated or corrupt PNG"),
    "corrupt png": (_corrupt, "corrupt"),
    "depth without rgb": (_remove_rgb, "has no rgb frame"),
    "rgb without depth": (_remove_depth, "has no depth frame"),
    "gap in numbering": (_gap, "gap in its frame numbering: frame(s) 3 missing"),  # a frame number, not 3.0
    "mask without depth or rgb": (_mask_only, "mask frame 4 of towel_1_move1 has no depth and no rgb frame"),
    "misnamed garment folder": (_misnamed_folder, "matches no garment name, so none of its captures is imported"),
    "duplicate frame": (_duplicate, "duplicate depth frame"),
    "mismatched resolution": (_resolution, "resolution 40x30 differs"),
    "8-bit depth": (_eight_bit, "8-bit depth where 16-bit"),
    "all-zero depth": (_all_zero, "all zeros"),
    "unknown shape": (_unknown_shape, "unknown shape name 'scarf'"),
    "conflicting weights": (_conflicting_weights, "conflicting weight labels"),
    "video shorter than the window": (_short_video, "fewer than the 4 an LSTM window needs"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_input_fails_naming_the_file_and_leaves_raw_data_alone(case, tmp_path):
    root = make_raw_capture(tmp_path / "cap")
    damage, message = BAD[case]
    bad_path = damage(root)
    before = tree_digest(root)
    with pytest.raises(CaptureImportError) as err:
        run_import(root, tmp_path / "out", progress=False)
    text = str(err.value)
    assert message in text
    assert str(bad_path) in text
    assert "on_error: skip" in text  # says what to do
    assert not (tmp_path / "out" / "manifest.csv").exists()
    assert tree_digest(root) == before


@pytest.mark.parametrize("case", [c for c in BAD if c != "conflicting weights"])
def test_skip_mode_lists_every_skipped_file(case, tmp_path):
    root = make_raw_capture(tmp_path / "cap")
    damage, message = BAD[case]
    bad_path = damage(root)
    before = tree_digest(root)
    res = run_import(root, tmp_path / "out", on_error="skip", progress=False)
    reasons = [p["reason"] for p in res.summary["skipped"] if p["path"] == str(bad_path)]
    assert reasons and message in reasons[0]
    assert str(bad_path) not in set(res.manifest.depth_path) | set(res.manifest.rgb_path)
    assert tree_digest(root) == before


def test_skip_mode_drops_a_garment_with_conflicting_weights(tmp_path):
    root = make_raw_capture(tmp_path / "cap")
    _conflicting_weights(root)
    res = run_import(root, tmp_path / "out", on_error="skip", progress=False)
    assert "towel_1" not in set(res.manifest.garment) and "pant_1" in set(res.manifest.garment)


def test_release_conflicting_weight_labels_name_the_csv_row(tmp_path):
    root = make_release(tmp_path / "r", frames=4)
    csv = root / "LOOD_75_full.csv"
    t = pd.read_csv(csv)
    t.loc[t.index[-1], ["Weight", "ID_W"]] = ["heavy", 2]
    t.to_csv(csv, index=False)
    with pytest.raises(
        CaptureImportError, match=r"LOOD_75_full.csv:\d+: garment towel_2 has conflicting weight labels"
    ):
        run_import(root, tmp_path / "out", progress=False)


def test_release_unknown_shape_and_16bit_expectation(tmp_path):
    root = make_release(tmp_path / "r", garments=(("scarf", 1, "light"),), with_csv=False)
    with pytest.raises(CaptureImportError, match="unknown shape name 'scarf'"):
        run_import(root, tmp_path / "out", progress=False)
    root = make_release(tmp_path / "r8", depth_bits=8)
    with pytest.raises(CaptureImportError, match="8-bit depth where 16-bit"):
        run_import(root, tmp_path / "out", release_depth_bits="16", progress=False)


def test_empty_folder(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(CaptureImportError, match="no captures found"):
        run_import(tmp_path / "empty", tmp_path / "out", progress=False)


def test_cli_exits_non_zero_with_the_message(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    assert cli_main(["import", str(tmp_path / "empty"), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "cpdyn import: error:" in err and str(tmp_path / "empty") in err
    root = make_raw_capture(tmp_path / "ok")
    assert cli_main(["import", str(root), "--out", str(tmp_path / "out")]) == 0


def test_raw_drops_with_simulator_ground_truth_get_their_phases(raw_capture, tmp_path):
    truth = pd.DataFrame(
        {
            "frame": [1, 2, 3, 4, 5],
            "timestamp_s": [0.0, 0.1, 0.2, 0.3, 0.4],
            "phase": ["approach", "lift", "hold", "fall", "fall"],
            "grasped": [0, 1, 1, 0, 0],
            "centroid_height_m": [0.0, 0.3, 0.5, 0.2, 0.0],
        }
    )
    truth.to_csv(raw_capture / "towel_1" / "move1" / "frames.csv", index=False)
    run_import(raw_capture, tmp_path / "out", progress=False)
    m = pd.read_csv(tmp_path / "out" / "manifest.csv", keep_default_na=False)
    towel = m[m.video_id == "towel_1_move1"].sort_values("frame")
    assert towel.phase.tolist() == ["approach", "lift", "hold", "fall", "settled"]
    assert (m[m.garment == "pant_1"].phase == "").all()  # no ground truth: no phase, nothing invented


def test_unreadable_ground_truth_names_the_file(raw_capture, tmp_path):
    bad = raw_capture / "towel_1" / "move1" / "frames.csv"
    bad.write_text("frame,timestamp_s\n1,0.0\n")
    before = tree_digest(raw_capture)
    with pytest.raises(CaptureImportError, match=r"towel_1/move1/frames\.csv.*phase.*regenerate"):
        run_import(raw_capture, tmp_path / "out", progress=False)
    assert tree_digest(raw_capture) == before and not (tmp_path / "out").exists()


def test_a_misnamed_folder_names_the_pattern_the_closest_garment_and_the_garment_left_without_drops(tmp_path):
    root = make_raw_capture(tmp_path / "cap")
    _misnamed_folder(root)
    with pytest.raises(CaptureImportError) as err:
        run_import(root, tmp_path / "out", progress=False)
    text = str(err.value)
    assert "<shape>_<number>/<drop>" in text and "the closest garment is towel_1" in text
    assert "rename it to towel_1" in text and "garment towel_1 of the catalogue has no drop" in text
    res = run_import(root, tmp_path / "out", on_error="skip", progress=False)
    listed = [p["reason"] for p in res.summary["skipped"]]
    assert any("Towel-1 matches no garment name" in r for r in listed)
    assert any("garment towel_1 of the catalogue has no drop" in r for r in listed)
    assert "towel_1" not in set(res.manifest.garment) and len(set(res.manifest.garment)) > 0
