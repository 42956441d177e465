"""Faults at every entry point, as a new user meets them: wrong data that used to import silently, ordinary
filesystem faults, values with no bounds, inputs the import accepted but a later stage could not use, and
intermediates cut or replaced between stages. Each ends in a named error and a non-zero exit (never a
traceback), or in a correct result where the input is harmless; the source is never written."""

import errno
import json
import os
import shutil

import cv2
import numpy as np
import pandas as pd
import pytest
import torch

from cpdyn.errors import CpdynError, ParamError
from tests.conftest import make_raw_capture, tree_digest
from tests.importing import run_import
from tests.test_bad_inputs import _cli, _import


def _frame_path(root, modality="depth", frame=3, garment="towel_1", ext="png"):
    return root / garment / "move1" / modality / f"{frame:03d}.{ext}"


def _refused(capsys, root, out, *needles):
    """Import ``root``: exit 2, every needle in the one-line error, no traceback, the source untouched."""
    before = tree_digest(root)
    code, err = _import(capsys, root, out)
    assert code == 2, err
    assert "Traceback" not in err and err.startswith("cpdyn import: error: "), err
    for needle in needles:
        assert needle in err, (needle, err)
    assert tree_digest(root) == before and not out.exists()
    return err


# --------------------------------------------------------------------------- wrong data that used to import


def test_a_depth_png_with_three_different_channels_is_refused_and_grey_stored_as_colour_accepted(tmp_path, capsys):
    root = make_raw_capture(tmp_path / "c")
    path = _frame_path(root)
    depth = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    cv2.imwrite(str(path), np.dstack([depth, depth // 2, depth // 3]))  # 16-bit, 3 channels that differ
    _refused(capsys, root, tmp_path / "out", str(path), "3 different channels", "single-channel")

    cv2.imwrite(str(path), np.dstack([depth, depth, depth]))  # the same value three times: harmless
    code, err = _import(capsys, root, tmp_path / "out")
    assert code == 0, err


def test_a_grayscale_rgb_jpeg_is_refused(tmp_path, capsys):
    root = make_raw_capture(tmp_path / "c")
    png = _frame_path(root, "rgb")
    grey = cv2.cvtColor(cv2.imread(str(png)), cv2.COLOR_BGR2GRAY)
    png.unlink()
    cv2.imwrite(str(_frame_path(root, "rgb", ext="jpg")), grey)
    _refused(capsys, root, tmp_path / "out", "rgb/003.jpg", "grayscale (1 channel)", "in colour")


def test_a_jpeg_cut_mid_scan_is_refused_even_with_its_end_marker(tmp_path, capsys):
    root = make_raw_capture(tmp_path / "c")
    png = _frame_path(root, "rgb")
    ok, buf = cv2.imencode(".jpg", cv2.imread(str(png)))
    png.unlink()
    data = buf.tobytes()
    cut = data[: len(data) * 8 // 10] + b"\xff\xd9"  # the headers whole, the scan cut: libjpeg fills the rest in
    assert cv2.imdecode(np.frombuffer(cut, np.uint8), cv2.IMREAD_UNCHANGED) is not None
    _frame_path(root, "rgb", ext="jpg").write_bytes(cut)
    _refused(capsys, root, tmp_path / "out", "rgb/003.jpg", "premature end of data segment")


def test_a_frame_numbered_000_is_refused(tmp_path, capsys):
    root = make_raw_capture(tmp_path / "c")
    for modality in ("rgb", "depth"):
        shutil.copy(_frame_path(root, modality, 1), _frame_path(root, modality, 0))
    _refused(capsys, root, tmp_path / "out", "000.png", "frames are numbered from 1")


@pytest.mark.parametrize("edit", ["reversed", "duplicated"])
def test_ground_truth_rows_out_of_frame_order_are_refused(tmp_path, capsys, edit):
    root = make_raw_capture(tmp_path / "c")
    truth = pd.DataFrame(
        {
            "frame": range(1, 6),
            "timestamp_s": np.arange(5) / 30,
            "phase": ["approach", "lift", "hold", "fall", "fall"],
            "grasped": [0, 1, 1, 0, 0],
            "centroid_height_m": [0.01, 0.2, 0.4, 0.2, 0.01],
        }
    )
    truth = truth.iloc[::-1] if edit == "reversed" else pd.concat([truth, truth.iloc[[2]]])
    path = root / "towel_1" / "move1" / "frames.csv"
    truth.to_csv(path, index=False)
    _refused(capsys, root, tmp_path / "out", str(path), "must be in frame order")


def test_a_catalogue_with_one_garment_twice_is_refused_unless_the_rows_agree(tmp_path, capsys):
    root = make_raw_capture(tmp_path / "c")
    cat = pd.read_csv(root / "catalogue.csv")
    pd.concat([cat, cat.iloc[[0]].assign(grams=160.0)]).to_csv(root / "catalogue.csv", index=False)
    _refused(capsys, root, tmp_path / "out", "catalogue.csv:4", "conflicting weight labels", "160 g")

    pd.concat([cat, cat.iloc[[0]]]).to_csv(root / "catalogue.csv", index=False)  # the same row twice
    code, err = _import(capsys, root, tmp_path / "out")
    assert code == 0, err
    assert pd.read_csv(tmp_path / "out" / "videos.csv").set_index("garment").loc["towel_1", "grams"] == 150.0


def test_a_params_file_with_a_duplicate_key_is_refused_as_dvc_refuses_it(tmp_path, capsys):
    root = make_raw_capture(tmp_path / "c")
    params = tmp_path / "params.yaml"
    from tests.conftest import REPO

    lines = (REPO / "params.yaml").read_text().splitlines()
    at = lines.index("import:") + 1
    params.write_text("\n".join([*lines[: at + 1], "  on_error: skip", *lines[at + 1 :]]) + "\n")
    code, err = _import(capsys, root, tmp_path / "out", "--params", params)
    assert code == 2 and "appears twice in one mapping" in err and f"{params}: line" in err, err


@pytest.mark.parametrize("level", ["frame folder", "drop folder", "garment folder", "catalogue"])
def test_a_symlink_leaving_the_source_is_refused_at_every_level(tmp_path, capsys, level):
    root = make_raw_capture(tmp_path / "c")
    target = {
        "frame folder": root / "towel_1" / "move1" / "depth",
        "drop folder": root / "towel_1" / "move1",
        "garment folder": root / "towel_1",
        "catalogue": root / "catalogue.csv",
    }[level]
    outside = tmp_path / "outside" / target.name
    outside.parent.mkdir()
    shutil.move(target, outside)
    target.symlink_to(outside, target_is_directory=outside.is_dir())
    _refused(capsys, root, tmp_path / "out", str(target), "outside the source folder")


def test_frame_folders_that_all_link_outside_the_source_are_the_same_named_error(tmp_path, capsys):
    root = make_raw_capture(tmp_path / "c")
    outside = tmp_path / "outside"
    links = []
    for rgb in sorted(root.glob("*/move*/rgb")):  # every drop's RGB: no RGB frame is left to pair
        moved = outside / rgb.parent.parent.name / rgb.parent.name / "rgb"
        moved.parent.mkdir(parents=True)
        shutil.move(rgb, moved)
        rgb.symlink_to(moved, target_is_directory=True)
        links.append(rgb)
    err = _refused(capsys, root, tmp_path / "out", "outside the source folder")
    assert all(str(link) in err for link in links) and "Traceback" not in err and "internal error" not in err


def test_an_output_folder_that_is_a_symlink_loop_is_a_named_error(tmp_path, capsys):
    root = make_raw_capture(tmp_path / "c")
    out = tmp_path / "out"
    out.symlink_to(tmp_path / "other")
    (tmp_path / "other").symlink_to(out)
    err = _refused(capsys, root, out, "is a symbolic link loop", "give another output folder")
    assert "Traceback" not in err and not (tmp_path / "other").is_dir()


def test_symlink_loops_are_refused_without_a_traceback(tmp_path, capsys):
    root = make_raw_capture(tmp_path / "c")
    frame = _frame_path(root, frame=4)
    frame.unlink()
    frame.symlink_to(frame)  # a link to itself
    loop = root / "pant_9"
    loop.symlink_to(loop, target_is_directory=True)
    err = _refused(capsys, root, tmp_path / "out", "symbolic link loop")
    assert str(frame) in err and str(loop) in err


def test_cpdyn_stream_with_an_empty_selected_json_is_an_error(tmp_path, capsys):
    root = make_raw_capture(tmp_path / "c")
    (tmp_path / "build" / "ablation" / "fold1").mkdir(parents=True)
    (tmp_path / "build" / "ablation" / "folds.json").write_text('{"folds": [1]}')
    (tmp_path / "build" / "ablation" / "fold1" / "selected.json").write_text("{}")
    code, err = _cli(capsys, "stream", root, "--model", tmp_path / "build")
    assert code == 2 and "names no task's model" in err and "dvc repro -f ablation" in err, err


def test_cpdyn_stream_of_a_fold_the_run_did_not_train_names_the_folds_it_has(tmp_path, capsys):
    root = make_raw_capture(tmp_path / "c")
    (tmp_path / "build" / "ablation").mkdir(parents=True)
    (tmp_path / "build" / "ablation" / "folds.json").write_text('{"folds": [1, 2]}')
    code, err = _cli(capsys, "stream", root, "--model", tmp_path / "build", "--fold", "3")
    assert code == 2 and "fold 3: the run in" in err and "trained folds 1, 2" in err, err
    (tmp_path / "build" / "ablation" / "folds.json").write_text('{"folds": "all"}')
    code, err = _cli(capsys, "stream", root, "--model", tmp_path / "build")
    assert code == 2 and "folds.json: 'folds' must be a list of fold numbers" in err, err


def test_an_lstm_window_longer_than_the_videos_is_an_error_before_training():
    from cpdyn.dynamics.train import check_window
    from cpdyn.frames import VideoSet, video_frames

    videos = pd.DataFrame({"video_id": ["a", "b"], "garment": ["towel_1", "towel_2"]})
    blank = lambda n: video_frames({"depth": np.zeros((n, 8, 8), np.uint16)}, "depth", 16, "paper")
    data = VideoSet(videos, {"a": blank(4), "b": blank(3)})
    check_window(3, {"training": data}, "lstm.window")  # 3 frames and the 4th to predict
    with pytest.raises(ParamError, match=r"lstm.window 4 needs videos of at least 5 frames, but the longest training"):
        check_window(4, {"training": data}, "lstm.window")
    check_window(4, {"test": data}, "continuous.window", needed=0)


# --------------------------------------------------------------------------- ordinary filesystem faults


@pytest.mark.parametrize(
    "fault, message",
    [
        (errno.EACCES, "permission denied"),
        (errno.EROFS, "the file system is read-only"),
        (errno.ENOSPC, "no space left on the device"),
    ],
)
def test_an_unwritable_or_full_out_is_a_named_error_for_import_and_synth(tmp_path, capsys, monkeypatch, fault, message):
    """Root ignores permission bits, so the fault is raised where the output is created, as the OS raises it."""
    import tempfile

    root = make_raw_capture(tmp_path / "c")
    real_mkdtemp, real_mkstemp = tempfile.mkdtemp, tempfile.mkstemp

    def refuse(*args, dir=None, **kwargs):
        if str(dir).startswith(str(tmp_path / "ro")):
            raise OSError(fault, os.strerror(fault), str(dir))
        return (real_mkdtemp if refuse.kind == "dir" else real_mkstemp)(*args, dir=dir, **kwargs)

    refuse.kind = "dir"
    monkeypatch.setattr(tempfile, "mkdtemp", refuse)
    before = tree_digest(root)
    code, err = _import(capsys, root, tmp_path / "ro" / "out")
    assert code == 2 and message in err and str(tmp_path / "ro") in err and "Traceback" not in err, err
    assert tree_digest(root) == before and not (tmp_path / "ro" / "out").exists()

    refuse.kind = "file"
    monkeypatch.setattr(tempfile, "mkdtemp", real_mkdtemp)
    monkeypatch.setattr(tempfile, "mkstemp", refuse)
    small = ["--drops", "1", "--frames", "2", "--fps", "10", "--width", "32", "--height", "24", "--quiet"]
    code, err = _cli(capsys, "synth", "--out", tmp_path / "ro" / "s", "--shapes", "towel", *small)
    assert code == 2 and message in err and "Traceback" not in err, err
    assert not (tmp_path / "ro" / "s" / "session.json").exists()


def test_a_source_path_that_is_not_utf8_is_a_named_error(tmp_path, capsys):
    made = make_raw_capture(tmp_path / "c")  # OpenCV cannot write under such a name; the OS can rename to it
    root = tmp_path / os.fsdecode(b"caps-\xff")
    os.rename(made, root)
    code, err = _import(capsys, root, tmp_path / "out")
    assert code == 2 and "not valid UTF-8" in err and "Traceback" not in err, err


def test_an_os_error_that_is_not_an_ordinary_fault_is_still_a_bug(tmp_path, capsys, monkeypatch):
    import cpdyn.capture_import as ci

    def broken(*args, **kwargs):
        raise OSError(errno.EBADF, "Bad file descriptor")

    monkeypatch.setattr(ci, "import_captures", broken)
    code, err = _import(capsys, tmp_path, tmp_path / "out")
    assert code == 70 and "this is a bug in cpdyn" in err


# --------------------------------------------------------------------------- values with no bounds


@pytest.mark.parametrize(
    "args, message",
    [
        (["--seed", "-1"], "--seed must be in 0.."),
        (["--width", "100000"], "--width must be in 16..1280"),
        (["--frames", "1000000"], "--frames must be in 1..10000"),
        (["--frames", "9000", "--width", "1280", "--height", "1024"], "GiB in memory"),
        (["--mesh-spacing", "0.15"], "too coarse for"),
        (["--mesh-spacing", "5"], "--mesh-spacing must be in"),
        (["--fps", "0.0001"], "--fps must be in 1..120"),
        (["--fps", "1000000"], "--fps must be in 1..120"),
    ],
)
def test_synth_values_out_of_their_domain_are_refused_before_anything_is_written(tmp_path, capsys, args, message):
    out = tmp_path / "s"
    code, err = _cli(capsys, "synth", "--out", out, "--quiet", *args)
    assert code == 2 and message in err and "Traceback" not in err, err
    assert not out.exists()


def test_a_catalogue_scale_out_of_bounds_is_refused(tmp_path, capsys):
    (tmp_path / "cat.csv").write_text("shape,number,scale\ntowel,1,1000\n")
    code, err = _cli(capsys, "synth", "--out", tmp_path / "s", "--catalogue", tmp_path / "cat.csv", "--quiet")
    assert code == 2 and "line 2, column scale" in err and "0.2..3" in err, err
    assert not (tmp_path / "s").exists()


def test_a_failed_synth_leaves_no_session_and_a_corrected_rerun_goes_ahead(tmp_path, capsys, monkeypatch):
    import cpdyn.synth.generate as gen

    real = gen.simulate_drop

    def out_of_memory(*args, **kwargs):
        raise MemoryError("simulated")

    monkeypatch.setattr(gen, "simulate_drop", out_of_memory)
    out = tmp_path / "s"
    small = ["--shapes", "towel", "--garments-per-shape", "1", "--drops", "1", "--fps", "10", "--quiet", "--workers"]
    code, err = _cli(capsys, "synth", "--out", out, "--frames", "3", "--width", "32", "--height", "24", *small, "1")
    assert code == 70 and "MemoryError: simulated" in err  # an allocation failure mid-run (not a user's mistake)
    assert not (out / "session.json").exists() and not (out / "catalogue.csv").exists()
    monkeypatch.setattr(gen, "simulate_drop", real)
    code, err = _cli(capsys, "synth", "--out", out, "--frames", "2", "--width", "32", "--height", "24", *small, "1")
    assert code == 0, err
    assert json.loads((out / "session.json").read_text())["config"]["frames"] == 2


@pytest.mark.parametrize(
    "section, key, value, message",
    [
        ("ablation", "seed", -1, "ablation.seed must be >= 0"),
        ("lstm", "seed", -3, "lstm.seed must be >= 0"),
        ("continuous", "n_boot", 10**9, "continuous.n_boot must be <= 100000"),
        ("ablation", "head", "1024,-256", "every width must be in 1..65536"),
        ("ablation", "head", "wide", "use paper or relu-dropout or hidden widths"),
        ("run", "device", "cdua", "run.device 'cdua' is not a device"),
    ],
)
def test_stage_params_out_of_their_domain_are_param_errors(tmp_path, section, key, value, message):
    import yaml

    from cpdyn import config
    from tests.conftest import REPO

    params = yaml.safe_load((REPO / "params.yaml").read_text())
    params[section][key] = value
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params))
    with pytest.raises(ParamError, match=message.replace("(", r"\(").replace(".", r"\.")):
        config.load(section, tmp_path / "params.yaml")


def test_a_gpu_device_where_there_is_none_is_a_named_error(monkeypatch):
    from cpdyn.training import pick_device

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    with pytest.raises(CpdynError, match=r"run.device 'cuda': no CUDA GPU is visible here"):
        pick_device("cuda")
    assert pick_device("auto").type == "cpu" and pick_device("cpu").type == "cpu"


# --------------------------------------------------------------------------- accepted by the import, fatal later


def test_a_garment_the_catalogue_does_not_list_is_a_problem_not_an_unknown_weight(tmp_path, capsys):
    root = make_raw_capture(tmp_path / "c")
    cat = pd.read_csv(root / "catalogue.csv")
    cat[cat.garment != "pant_1"].to_csv(root / "catalogue.csv", index=False)
    _refused(capsys, root, tmp_path / "out", "garment pant_1 has no weight label")
    code, err = _import(capsys, root, tmp_path / "out", "--on-error", "skip")
    assert code == 0, err
    assert set(pd.read_csv(tmp_path / "out" / "videos.csv").garment) == {"towel_1"}


def test_a_video_without_a_weight_label_is_a_named_error_for_the_weight_task():
    from cpdyn.frames import VideoSet, video_frames

    videos = pd.DataFrame(
        {"video_id": ["a", "b"], "garment": ["towel_1", "pant_1"], "shape": ["towel", "pant"]}
    ).assign(weight_class=["light", "unknown"])
    blank = lambda n: video_frames({"depth": np.zeros((n, 8, 8), np.uint16)}, "depth", 16, "paper")
    data = VideoSet(videos, {"a": blank(2), "b": blank(2)})
    assert data.labels("shape").tolist() == [3, 0]
    with pytest.raises(CpdynError, match=r"1 garment\(s\) have no weight label .*pant_1.*leave weight out"):
        data.labels("weight")
    x, labels, _ = data.frames(("shape",))  # a shape-only run does not need weights
    assert set(labels) == {"shape"} and len(x) == 4


def test_the_import_figures_read_a_garment_grams_catalogue_with_a_capitalised_header(tmp_path):
    from cpdyn.capture_import.drop_truth import fall_table, weights_of_videos
    from cpdyn.synth.preview import session_garments

    root = make_raw_capture(tmp_path / "c")
    (root / "catalogue.csv").write_text("Garment,Grams\ntowel_1,150\npant_1,320\n")
    result = run_import(root, tmp_path / "out", workers=1, progress=False)
    weights = weights_of_videos(result.videos)
    assert weights == {"pant_1": ("heavy", 320.0), "towel_1": ("light", 150.0)}
    for drop in root.glob("*_*/move1"):  # the simulator's ground truth, so that each drop has a row
        pd.DataFrame(
            {"frame": [1, 2], "timestamp_s": [0, 0.1], "phase": ["hold", "fall"], "centroid_height_m": [0.5, 0.0]}
        ).to_csv(drop / "frames.csv", index=False)
    table = fall_table(root)  # labels from the catalogue itself: it has grams, no weight_class column
    assert dict(zip(table.garment, table.grams, strict=True)) == {"pant_1": 320.0, "towel_1": 150.0}
    assert set(table.weight_class) == {"unknown"}
    assert set(fall_table(root, weights).weight_class) == {"heavy", "light"}
    garments, why = session_garments(root)
    assert garments is None and "does not describe the garments" in why


# --------------------------------------------------------------------------- corrupt intermediates


def test_a_truncated_or_foreign_segmented_video_names_the_stage_to_rerun(tmp_path):
    from cpdyn.segmented import load_segmented

    good = tmp_path / "v.npz"
    arrays = {
        "depth": np.zeros((2, 8, 8), np.uint16),
        "rgb": np.zeros((2, 8, 8, 3), np.uint8),
        "mask": np.zeros((2, 8, 8), np.uint8),
        "frame": np.arange(2),
    }
    np.savez_compressed(good, **arrays)
    assert set(load_segmented(good)) == set(arrays)
    cut = tmp_path / "cut.npz"
    cut.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    objects = tmp_path / "objects.npz"
    np.savez(objects, **{**arrays, "depth": np.array([{"a": 1}, None], dtype=object)})
    lacking = tmp_path / "lacking.npz"
    np.savez(lacking, depth=arrays["depth"])
    for path in (cut, objects, lacking):
        with pytest.raises(CpdynError, match=r"dvc repro -f segment"):
            load_segmented(path)


def test_a_manifest_cut_mid_row_names_the_stage_to_rerun(tmp_path):
    from cpdyn.tables import MANIFEST_COLUMNS, read_stage_table

    root = make_raw_capture(tmp_path / "c")

    run_import(root, tmp_path / "imp", workers=1, progress=False)
    manifest = tmp_path / "imp" / "manifest.csv"
    assert len(read_stage_table(manifest, "import", MANIFEST_COLUMNS)) == 10
    text = manifest.read_text()
    manifest.write_text(text[: len(text) - 40])  # the last row cut
    with pytest.raises(CpdynError, match=r"line 11 has \d+ fields where the header has \d+ .*dvc repro -f import"):
        read_stage_table(manifest, "import", MANIFEST_COLUMNS)
    manifest.write_text(text.replace("video_id", "vid", 1))
    with pytest.raises(CpdynError, match=r"lacks the column\(s\) video_id"):
        read_stage_table(manifest, "import", MANIFEST_COLUMNS)


def test_model_files_with_the_wrong_contents_name_the_stage_to_rerun(tmp_path):
    from cpdyn.dynamics.paper_lstm import FeatureLSTM
    from cpdyn.dynamics.train import load_lstm
    from cpdyn.models import load_model

    lstm_path = tmp_path / "lstm_shape.pt"
    torch.save({"model": FeatureLSTM(9).state_dict()}, lstm_path)  # no map_hw
    with pytest.raises(CpdynError, match=r"lacks 'map_hw'.*dvc repro -f lstm"):
        load_lstm(lstm_path)
    torch.save({"model": FeatureLSTM(9).state_dict(), "map_hw": 16}, lstm_path)  # weights of another size
    with pytest.raises(CpdynError, match=r"weights do not fit the network.*dvc repro -f lstm"):
        load_lstm(lstm_path)
    torch.save({"model": FeatureLSTM(9).state_dict(), "map_hw": 9}, lstm_path)
    assert load_lstm(lstm_path)[0].map_hw == 9

    net_path = tmp_path / "net.pt"
    torch.save({"spec": {"backbone": "alexnet"}, "tasks": ["shape"], "model": {}}, net_path)
    with pytest.raises(CpdynError, match=r"does not describe a network; dvc repro -f ablation"):
        load_model(net_path)
    unknown_backbone = {"backbone": "nonet", "modality": "depth", "head": "16"}
    torch.save({"spec": unknown_backbone, "tasks": ["shape"], "model": {}}, net_path)
    with pytest.raises(CpdynError, match=r"dvc repro -f ablation"):
        load_model(net_path)
