"""Property-based fuzzing of the capture import (Hypothesis): malformed CSV and JSON, truncated and odd
images. Whatever the input, the import succeeds or raises a ``CpdynError``; no other exception, and the
source is left unchanged."""

import json
import shutil
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cpdyn.errors import CpdynError
from tests.conftest import make_raw_capture, make_release, tree_digest
from tests.importing import run_import

SETTINGS = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@pytest.fixture(scope="module")
def templates(tmp_path_factory):
    base = tmp_path_factory.mktemp("fuzz")
    return {"raw": make_raw_capture(base / "raw"), "release": make_release(base / "release", frames=2)}


def _import_copy(template: Path, mutate) -> None:
    """Copy ``template``, let ``mutate`` break it, import it: success or CpdynError, source unchanged."""
    work = Path(tempfile.mkdtemp(prefix="cpdyn-fuzz-"))
    try:
        source = work / "src"
        shutil.copytree(template, source)
        mutate(source)
        before = tree_digest(source)
        try:
            run_import(source, work / "out", progress=False, workers=1)
        except CpdynError:
            pass
        assert tree_digest(source) == before
    finally:
        shutil.rmtree(work, ignore_errors=True)


cells = st.one_of(
    st.sampled_from(
        ["towel_1", "pant_1", "blob_1", "towel_x", "", "150", "-3", "nan", "1e9", "light", "HEAVY", '"a,b"']
    ),
    st.text(max_size=12),
)
headers = st.lists(st.sampled_from(["garment", "Garment", "grams", "weight_class", "shape", "extra", ""]), max_size=4)


@st.composite
def csv_text(draw):
    header = draw(headers)
    rows = draw(st.lists(st.lists(cells, max_size=5), max_size=5))
    text = "\n".join([",".join(header), *(",".join(r) for r in rows)])
    prefix = draw(st.sampled_from(["", "\ufeff"]))
    newline = draw(st.sampled_from(["\n", "\r\n"]))
    return (prefix + text.replace("\n", newline)).encode("utf-8", "surrogatepass")


@SETTINGS
@given(data=st.one_of(csv_text(), st.binary(max_size=200)))
def test_fuzzed_catalogue(templates, data):
    _import_copy(templates["raw"], lambda src: (src / "catalogue.csv").write_bytes(data))


json_values = st.recursive(
    st.one_of(st.none(), st.booleans(), st.integers(-(10**12), 10**12), st.floats(allow_nan=True), st.text(max_size=8)),
    lambda inner: st.one_of(st.lists(inner, max_size=3), st.dictionaries(st.text(max_size=6), inner, max_size=3)),
    max_leaves=8,
)
session_dicts = st.fixed_dictionaries(
    {},
    optional={
        "width": json_values,
        "height": json_values,
        "fps": json_values,
        "frames_per_drop": json_values,
        "config": st.one_of(json_values, st.fixed_dictionaries({"drops": json_values})),
    },
)


@SETTINGS
@given(session=st.one_of(session_dicts, json_values), raw=st.booleans())
def test_fuzzed_session_json(templates, session, raw):
    text = json.dumps(session) if not raw else json.dumps(session)[:-1]  # raw: cut off, invalid JSON

    _import_copy(templates["raw"], lambda src: (src / "session.json").write_text(text))


@SETTINGS
@given(
    cut=st.integers(0, 400), flip=st.integers(0, 400), byte=st.integers(0, 255), which=st.sampled_from(["depth", "rgb"])
)
def test_fuzzed_image_bytes(templates, cut, flip, byte, which):
    def mutate(src):
        path = src / "towel_1" / "move1" / which / "002.png"
        data = bytearray(path.read_bytes())
        if flip < len(data):
            data[flip] = byte
        path.write_bytes(bytes(data[: max(len(data) - cut, 0)]) if cut else bytes(data))

    _import_copy(templates["raw"], mutate)


@SETTINGS
@given(
    data=st.one_of(csv_text(), st.binary(max_size=200)), which=st.sampled_from(["LOOD_25_full.csv", "LOOD_75_full.csv"])
)
def test_fuzzed_release_split_csv(templates, data, which):
    def mutate(src):
        head = (src / which).read_bytes().split(b"\n", 1)[0]
        (src / which).write_bytes(head + b"\n" + data if data[:1] != b"\xff" else data)

    _import_copy(templates["release"], mutate)


# --------------------------------------------------------------------------- valid inputs are accepted


def _accepted(template: Path, mutate):
    """Copy ``template``, let ``mutate`` write a valid variant, import it: it must succeed (no CpdynError)."""
    import pandas as pd

    work = Path(tempfile.mkdtemp(prefix="cpdyn-fuzz-"))
    try:
        source = work / "src"
        shutil.copytree(template, source)
        mutate(source)
        run_import(source, work / "out", progress=False, workers=1)
        return pd.read_csv(work / "out" / "videos.csv")
    finally:
        shutil.rmtree(work, ignore_errors=True)


@SETTINGS
@given(
    grams=st.tuples(st.floats(1, 2000), st.floats(1, 2000)),
    case=st.sampled_from([str.lower, str.upper, str.title]),
    with_class=st.booleans(),
    bom=st.booleans(),
    newline=st.sampled_from(["\n", "\r\n"]),
    reverse=st.booleans(),
    pad=st.sampled_from(["", " "]),
)
def test_valid_catalogues_are_accepted_with_their_weights(
    templates, grams, case, with_class, bom, newline, reverse, pad
):
    from cpdyn.labels import weight_class_from_grams

    garments = dict(zip(("towel_1", "pant_1"), grams, strict=True))
    expected = {g: weight_class_from_grams(w, (180.0, 300.0)) for g, w in garments.items()}
    header = ["garment", "grams"] + (["weight_class"] if with_class else [])
    rows = [[g, repr(w)] + ([expected[g]] if with_class else []) for g, w in garments.items()]
    rows = rows[::-1] if reverse else rows
    text = newline.join(",".join(pad + c + pad for c in r) for r in [[case(h) for h in header], *rows]) + newline
    data = ("\ufeff" if bom else "") + text
    videos = _accepted(templates["raw"], lambda src: (src / "catalogue.csv").write_text(data, newline=""))
    assert dict(zip(videos["garment"], videos["weight_class"], strict=True)) == expected


@SETTINGS
@given(
    fps=st.floats(0.5, 120),
    frames_per_drop=st.integers(5, 1000),
    keys=st.sets(st.sampled_from(["fps", "frames_per_drop", "config", "layout"])),
)
def test_valid_session_json_is_accepted(templates, fps, frames_per_drop, keys):
    """The template's drops are 5 frames of 80x60, which the session must say (without it 640x480 is expected,
    and with its synth config a drop of fewer frames than declared is an interrupted run)."""
    frames_per_drop = 5 if "config" in keys else frames_per_drop  # else only a bound on frame numbers
    optional = {"fps": fps, "frames_per_drop": frames_per_drop, "config": {"drops": 1}, "layout": "cpdyn-raw"}
    session = {"width": 80, "height": 60, **{k: v for k, v in optional.items() if k in keys}}
    videos = _accepted(templates["raw"], lambda src: (src / "session.json").write_text(json.dumps(session)))
    assert len(videos) == 2 and (videos["frames"] == 5).all()
