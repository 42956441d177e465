"""Bad inputs as people really have them: every one ends in a clear error (file, problem, fix) and a
non-zero exit, or in a correct import; never a traceback, never silent wrong data, never a write into
the source."""

import json
import os
import shutil
import struct
import zlib

import cv2
import numpy as np
import pandas as pd
import pytest

from cpdyn.capture_import import declared_size
from cpdyn.cli import main
from tests.conftest import make_raw_capture, make_release, tree_digest
from tests.importing import run_import


def _cli(capsys, *args):
    code = main([str(a) for a in args])
    captured = capsys.readouterr()
    return code, captured.err


def _import(capsys, source, out, *extra):
    return _cli(capsys, "import", source, "--out", out, "--quiet", "--workers", "1", *extra)


def _png_declaring(width, height, bits=16, colour=2):
    """A small file whose PNG header declares ``width`` x ``height`` (the data is one tiny IDAT)."""

    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    ihdr = struct.pack(">IIBBBBB", width, height, bits, colour, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"\0" * 64)) + chunk(b"IEND", b"")


# --------------------------------------------------------------------------- release split CSVs


def _rewrite_csvs(root, edit):
    for csv in sorted(root.glob("LOOD_*.csv")):
        csv.write_bytes(edit(csv.read_bytes()))


@pytest.mark.parametrize(
    "edit",
    [
        pytest.param(lambda b: b"\xef\xbb\xbf" + b, id="utf8-bom"),
        pytest.param(
            lambda b: b.replace(
                b"Name,Clothing,Category,Weight,ID,No,ID_W", b"name,clothing,category,weight,id,no,id_w"
            ),
            id="lowercase-header",
        ),
        pytest.param(lambda b: b.replace(b"\n", b"\r\n"), id="crlf"),
    ],
)
def test_release_csvs_with_bom_lowercase_header_or_crlf_keep_their_labels(tmp_path, capsys, edit):
    root = make_release(tmp_path / "r")
    _rewrite_csvs(root, edit)
    code, err = _import(capsys, root, tmp_path / "out")
    assert code == 0, err
    videos = pd.read_csv(tmp_path / "out" / "videos.csv")
    assert set(videos["weight_class"]) == {"medium", "light"}  # never "unknown"


@pytest.mark.parametrize(
    "edit, message",
    [
        pytest.param(lambda b: b.replace(b",ID_W", b"", 1), "is not the release split header", id="missing-column"),
        pytest.param(
            lambda b: b.replace(b",ID_W", b",ID_W,Extra", 1), "is not the release split header", id="extra-column"
        ),
        pytest.param(
            lambda b: b.replace(b"\n", b",7\n", 2).replace(b",ID_W,7", b",ID_W", 1),
            "cannot be read as CSV",
            id="ragged-row",
        ),
        pytest.param(
            lambda b: b.replace(b"medium", b"m\xe9dium", 1) if b"medium" in b else b.replace(b"light", b"l\xefght", 1),
            "is not UTF-8",
            id="non-utf8",
        ),
    ],
)
def test_broken_release_csvs_are_errors_not_unknown_weights(tmp_path, capsys, edit, message):
    root = make_release(tmp_path / "r")
    _rewrite_csvs(root, edit)
    before = tree_digest(root)
    code, err = _import(capsys, root, tmp_path / "out")
    assert code == 2 and message in err and "LOOD_" in err and "Traceback" not in err, err
    assert tree_digest(root) == before and not (tmp_path / "out").exists()


# --------------------------------------------------------------------------- session.json and catalogue.csv


@pytest.mark.parametrize(
    "content, message",
    [
        ("[1, 2]", "must be a JSON object, got a list"),
        ('{"width": "160px"}', "'width' must be a whole number >= 16, got '160px'"),
        ('{"width": 8}', "'width' must be a whole number >= 16"),
        ('{"height": 60.5}', "'height' must be a whole number"),
        ('{"fps": 0}', "'fps' must be a number > 0, got 0"),
        ('{"fps": -30}', "'fps' must be a number > 0"),
        ('{"fps": true}', "'fps' must be a number > 0"),
        ('{"frames_per_drop": 0}', "'frames_per_drop' must be a whole number >= 1"),
        ('{"config": {"drops": -1}}', "config.drops must be a whole number >= 1"),
        ("{not json", "is not valid UTF-8 JSON"),
        (b"\xff\xfe{}", "is not valid UTF-8 JSON"),
    ],
)
def test_bad_session_json_names_the_key_and_the_fix(tmp_path, capsys, content, message):
    root = make_raw_capture(tmp_path / "c")
    path = root / "session.json"
    path.write_bytes(content if isinstance(content, bytes) else content.encode())
    code, err = _import(capsys, root, tmp_path / "out")
    assert code == 2 and "session.json" in err and message in err and "Traceback" not in err, err


@pytest.mark.parametrize(
    "content, message",
    [
        ("", "the file is empty"),
        ("garment,grams\ntowel_1,150,9\npant_1,320\n", "give every row as many fields as the header"),
        ("garment,grams\ntowel_1,-5\npant_1,320\n", ":2, column grams: '-5' is not a weight in grams > 0"),
        ("garment,grams\ntowel_1,abc\npant_1,320\n", "column grams: 'abc'"),
        (
            "garment,weight_class\ntowel_1,huge\npant_1,heavy\n",
            ":2, column weight_class: 'huge' is not one of light, medium, heavy",
        ),
        ("garment,grams\nblob_1,150\n", "column garment: 'blob_1' is not a garment id"),
        ("garment,grams,weight_class\ntowel_1,,\npant_1,320,\n", "garment towel_1 has neither grams nor weight_class"),
        ("name,grams\ntowel_1,150\n", "a catalogue needs a 'garment' column"),
        (b"garment,grams\ntowel_1,15\xff0\n", "is not UTF-8 text"),
    ],
)
def test_bad_catalogue_rows_name_file_line_and_column(tmp_path, capsys, content, message):
    root = make_raw_capture(tmp_path / "c")
    (root / "catalogue.csv").write_bytes(content if isinstance(content, bytes) else content.encode())
    code, err = _import(capsys, root, tmp_path / "out")
    assert code == 2 and "catalogue.csv" in err and message in err and "Traceback" not in err, err


def test_catalogue_with_bom_crlf_and_capitalised_header_is_read(tmp_path, capsys):
    root = make_raw_capture(tmp_path / "c")
    (root / "catalogue.csv").write_bytes(b"\xef\xbb\xbfGarment,Grams\r\ntowel_1,150\r\npant_1,320\r\n")
    code, err = _import(capsys, root, tmp_path / "out")
    assert code == 0, err
    assert set(pd.read_csv(tmp_path / "out" / "videos.csv")["weight_class"]) == {"light", "heavy"}


def test_a_catalogue_that_does_not_exist_is_an_error_not_unknown_weights(tmp_path, capsys):
    root = make_raw_capture(tmp_path / "c")
    code, err = _import(capsys, root, tmp_path / "out", "--catalogue", tmp_path / "nope.csv")
    assert code == 2 and "nope.csv: garment catalogue not found" in err


# --------------------------------------------------------------------------- --out and the source


def test_out_is_never_the_source_or_inside_it_or_a_file(tmp_path, capsys):
    root = make_raw_capture(tmp_path / "c")
    before = tree_digest(root)
    for out, message in ((root, "is inside the source"), (root / "sub", "is inside the source")):
        code, err = _import(capsys, root, out)
        assert code == 2 and message in err, err
    (tmp_path / "file.txt").write_text("x")
    code, err = _import(capsys, root, tmp_path / "file.txt")
    assert code == 2 and "is a file" in err
    other = tmp_path / "mine"
    other.mkdir()
    (other / "thesis.tex").write_text("precious")
    code, err = _import(capsys, root, other)
    assert code == 2 and "holds other files (thesis.tex)" in err and (other / "thesis.tex").read_text() == "precious"
    assert tree_digest(root) == before and not (root / "sub").exists()


def test_an_earlier_import_folder_is_replaced_whole(tmp_path, capsys):
    root = make_raw_capture(tmp_path / "c")
    assert _import(capsys, root, tmp_path / "out")[0] == 0
    assert _import(capsys, root, tmp_path / "out")[0] == 0  # its own outputs only: replaced
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["import_summary.json", "manifest.csv", "videos.csv"]


# --------------------------------------------------------------------------- frames: numbers, sizes, kinds of file


def _depth_dir(root, garment="towel_1", drop=1):
    return root / garment / f"move{drop}" / "depth"


def test_a_huge_frame_number_is_refused_without_allocating(tmp_path, capsys):
    root = make_raw_capture(tmp_path / "c")
    for sub in ("depth", "rgb"):
        src = root / "towel_1" / "move1" / sub / "005.png"
        shutil.copy(src, src.with_name("99999999999.png"))
    code, err = _import(capsys, root, tmp_path / "out")
    assert code == 2 and "frame number 99999999999 is above the 100000 frames" in err
    code, err = _import(capsys, root, tmp_path / "out", "--on-error", "skip")
    assert code == 0, err
    assert pd.read_csv(tmp_path / "out" / "manifest.csv")["frame"].max() == 5


def test_frame_numbers_are_bounded_by_the_sessions_declared_count(tmp_path, capsys):
    root = make_raw_capture(tmp_path / "c", frames=5)
    session = json.loads((root / "session.json").read_text())
    (root / "session.json").write_text(json.dumps({**session, "frames_per_drop": 4}))
    code, err = _import(capsys, root, tmp_path / "out")
    assert code == 2 and "frame number 5 is above the 4 frames per drop that session.json declares" in err


@pytest.mark.parametrize(
    "data, message",
    [
        (_png_declaring(30000, 30000), "declares 30000x30000 pixels: not decoded"),
        (_png_declaring(0, 10), "declares 0x10 pixels"),
        (b"\x89PNG\r\n\x1a\n" + b"\0" * 40 + b"IEND\xaeB`\x82", "has no readable PNG or JPEG header"),
    ],
)
def test_an_image_header_is_checked_before_decoding(tmp_path, capsys, data, message):
    root = make_raw_capture(tmp_path / "c")
    (_depth_dir(root) / "003.png").write_bytes(data)
    code, err = _import(capsys, root, tmp_path / "out")
    assert code == 2 and "003.png" in err and message in err, err


def test_the_pixel_limit_is_a_param(tmp_path, capsys):
    root = make_raw_capture(tmp_path / "c", size=(60, 80))
    code, err = _import(capsys, root, tmp_path / "out", "--max-image-pixels", 80 * 60 - 1)
    assert code == 2 and "declares 80x60 pixels" in err and "import.max_image_pixels" in err
    assert _import(capsys, root, tmp_path / "out", "--max-image-pixels", 80 * 60)[0] == 0


def test_declared_size_of_png_and_jpeg_headers():
    ok, jpg = cv2.imencode(".jpg", np.zeros((37, 53, 3), np.uint8))
    assert declared_size(jpg.tobytes()) == (53, 37)
    ok, png = cv2.imencode(".png", np.zeros((21, 34), np.uint16))
    assert declared_size(png.tobytes()) == (34, 21)
    assert declared_size(b"GIF89a") is None and declared_size(b"\xff\xd8\xff") is None


def test_a_huge_jpeg_header_is_refused(tmp_path, capsys):
    root = make_raw_capture(tmp_path / "c")
    ok, jpg = cv2.imencode(".jpg", np.zeros((60, 80, 3), np.uint8))
    data = bytearray(jpg.tobytes())
    sof = data.find(b"\xff\xc0")
    data[sof + 5 : sof + 9] = struct.pack(">HH", 40000, 40000)
    rgb = root / "towel_1" / "move1" / "rgb"
    (rgb / "002.png").unlink()
    (rgb / "002.jpg").write_bytes(bytes(data))
    code, err = _import(capsys, root, tmp_path / "out")
    assert code == 2 and "002.jpg" in err and "declares 40000x40000 pixels" in err


def test_a_fifo_in_place_of_a_frame_is_refused_without_blocking(tmp_path, capsys):
    root = make_raw_capture(tmp_path / "c")
    frame = _depth_dir(root) / "002.png"
    frame.unlink()
    os.mkfifo(frame)
    code, err = _import(capsys, root, tmp_path / "out")
    assert code == 2 and "002.png" in err and "is not a regular file" in err, err


def test_symlinks_that_leave_the_source_are_refused_and_inner_ones_followed(tmp_path, capsys):
    root = make_raw_capture(tmp_path / "c")
    outside = tmp_path / "elsewhere.png"
    frame = _depth_dir(root) / "004.png"
    shutil.copy(frame, outside)
    frame.unlink()
    frame.symlink_to(outside)
    code, err = _import(capsys, root, tmp_path / "out")
    assert code == 2 and "is a symbolic link to" in err and "outside the source folder" in err
    frame.unlink()
    frame.symlink_to(_depth_dir(root) / "003.png")  # inside the source: followed
    assert _import(capsys, root, tmp_path / "out")[0] == 0


# --------------------------------------------------------------------------- an interrupted synth session


def _declare(root, drops, frames_per_drop=None):
    session = json.loads((root / "session.json").read_text())
    session["config"] = {"drops": drops}
    if frames_per_drop:
        session["frames_per_drop"] = frames_per_drop
    (root / "session.json").write_text(json.dumps(session))


def test_an_incomplete_synth_session_is_an_error_or_skipped_with_a_word(tmp_path, capsys):
    root = make_raw_capture(tmp_path / "c", drops=1)
    _declare(root, drops=2)
    code, err = _import(capsys, root, tmp_path / "out")
    assert code == 2 and "drop 2 of towel_1 is missing: session.json declares 2 drops per garment" in err
    assert "rerun the same cpdyn synth command" in err
    code, err = _import(capsys, root, tmp_path / "out", "--on-error", "skip")
    assert code == 0, err
    summary = json.loads((tmp_path / "out" / "import_summary.json").read_text())
    assert sum("is missing" in s["reason"] for s in summary["skipped"]) == 2  # towel_1 and pant_1, drop 2


def test_a_drop_shorter_than_declared_is_an_error(tmp_path, capsys):
    root = make_raw_capture(tmp_path / "c", drops=1, frames=5)
    _declare(root, drops=1, frames_per_drop=5)
    for sub in ("depth", "rgb", "mask"):
        (root / "pant_1" / "move1" / sub / "005.png").unlink()
    code, err = _import(capsys, root, tmp_path / "out")
    assert code == 2 and "drop 1 of pant_1 has 4 of the 5 frames session.json declares" in err


# --------------------------------------------------------------------------- CLI numbers


@pytest.mark.parametrize(
    "args",
    [
        ["--min-frames", "0"],
        ["--workers", "0"],
        ["--max-image-pixels", "0"],
        ["--light-max-g", "-1"],
        ["--light-max-g", "abc"],
    ],
)
def test_import_numbers_are_validated_by_the_cli(tmp_path, capsys, args):
    root = make_raw_capture(tmp_path / "c")
    with pytest.raises(SystemExit) as exit_:
        main(["import", str(root), "--out", str(tmp_path / "out"), *args])
    assert exit_.value.code == 2 and args[0] in capsys.readouterr().err


def test_weight_thresholds_must_be_ordered(tmp_path, capsys):
    root = make_raw_capture(tmp_path / "c")
    code, err = _import(capsys, root, tmp_path / "out", "--light-max-g", 400, "--heavy-min-g", 300)
    assert code == 2 and "import.light_max_g (400) must be below import.heavy_min_g (300)" in err


# --------------------------------------------------------------------------- cpdyn synth --out


def test_synth_writes_only_into_new_empty_or_its_own_folders(tmp_path, capsys):
    release = make_release(tmp_path / "release")
    before = tree_digest(release)
    small = ["--drops", "1", "--frames", "2", "--fps", "10", "--width", "32", "--height", "24", "--quiet"]
    code, err = _cli(capsys, "synth", "--out", release, *small)
    assert code == 2 and "is not empty and holds no cpdyn synth session" in err
    assert tree_digest(release) == before
    (tmp_path / "f").write_text("x")
    code, err = _cli(capsys, "synth", "--out", tmp_path / "f", *small)
    assert code == 2 and "is a file" in err
    session = tmp_path / "s"
    session.mkdir()
    (session / "session.json").write_text(json.dumps({"config": {"seed": 1}}))
    (session / "towel_1" / "move1").mkdir(parents=True)
    (session / "towel_1" / "move1" / "frames.csv").write_text("frame\n1\n")  # a finished drop of that config
    code, err = _cli(capsys, "synth", "--out", session, *small)
    assert code == 2 and "was written by a different synth configuration" in err and "Traceback" not in err
    # a session that finished no drop (its run was killed before the first) is taken over by another config
    (session / "towel_1" / "move1" / "frames.csv").unlink()
    code, err = _cli(capsys, "synth", "--out", session, "--shapes", "towel", "--garments-per-shape", "1", *small)
    assert code == 0, err
    assert json.loads((session / "session.json").read_text())["config"]["frames"] == 2
    assert (session / "towel_1" / "move1" / "frames.csv").is_file()


def test_an_internal_error_shows_its_traceback_and_says_it_is_a_bug(tmp_path, capsys, monkeypatch):
    import cpdyn.capture_import as ci

    def broken(*args, **kwargs):
        raise ZeroDivisionError("boom")

    monkeypatch.setattr(ci, "import_captures", broken)
    code, err = _import(capsys, tmp_path, tmp_path / "out")
    assert code == 70 and "Traceback" in err and "this is a bug in cpdyn" in err


def test_import_api_refuses_the_source_as_out(tmp_path):
    from cpdyn.capture_import import CaptureImportError

    root = make_raw_capture(tmp_path / "c")
    with pytest.raises(CaptureImportError, match="inside the source"):
        run_import(root, root / "build", progress=False)


def test_a_catalogue_that_names_a_column_twice_is_refused(tmp_path, capsys):
    root = make_raw_capture(tmp_path / "c")
    (root / "catalogue.csv").write_text("garment,grams,Garment\ntowel_1,150,pant_1\n")
    code, err = _import(capsys, root, tmp_path / "out")
    assert code == 2 and "catalogue.csv: line 1 names column(s) Garment, garment more than once" in err
