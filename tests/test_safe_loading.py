"""Model files hold tensors and plain data only: a pickle that carries code is refused before any of it runs."""

import json
import pathlib

import numpy as np
import pytest
import torch

from cpdyn.checkpoints import load_checkpoint, plain_state, resume, save_checkpoint
from cpdyn.cli import main
from cpdyn.dynamics import feature_cache as fc
from cpdyn.dynamics import train as dy
from cpdyn.errors import CpdynError
from cpdyn.models import load_model
from tests.conftest import REPO


class _Payload:
    """Unpickling this calls ``Path.touch(marker)``: the marker's existence shows that code ran."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (pathlib.Path.touch, (pathlib.Path(self.marker),))


def _malicious(path, marker, **extra):
    torch.save({"model": {"w": torch.zeros(2)}, "params": {}, "payload": _Payload(marker), **extra}, path)
    return path


def test_a_checkpoint_round_trips_as_plain_data(tmp_path):
    state = {
        "epoch": np.int64(3),
        "loss": np.float32(0.25),
        "history": [{"acc": np.float64(0.5)}],
        "shape": (2, 3),
        "array": np.arange(4.0),
        "model": {"w": torch.ones(2)},
        "name": "x",
        "best": None,
        "flag": np.bool_(True),
    }
    save_checkpoint(tmp_path / "c.pt", **state)
    back = load_checkpoint(tmp_path / "c.pt")
    assert back["epoch"] == 3 and type(back["epoch"]) is int
    assert back["loss"] == 0.25 and type(back["loss"]) is float
    assert back["history"] == [{"acc": 0.5}] and back["shape"] == [2, 3] and back["flag"] is True
    assert torch.equal(back["array"], torch.arange(4.0, dtype=torch.float64)) and torch.equal(
        back["model"]["w"], torch.ones(2)
    )
    with pytest.raises(TypeError, match="tensors and plain data only, not set"):
        plain_state({"tasks": {"shape"}})


def test_a_malicious_pickle_is_refused_and_nothing_of_it_runs(tmp_path):
    marker = tmp_path / "ran"
    path = _malicious(tmp_path / "evil.pt", marker)
    with pytest.raises(CpdynError, match=r"evil\.pt holds more than tensors and plain data.*nothing in it ran"):
        load_checkpoint(path)
    with pytest.raises(CpdynError, match="evil.pt"):
        load_model(path)
    with pytest.raises(CpdynError, match="evil.pt"):
        dy.load_lstm(path)
    with pytest.warns(UserWarning, match="Training afresh"):
        assert resume(path, {}) is None  # a stale or foreign training checkpoint is retrained, not run
    assert not marker.exists()


def test_cpdyn_stream_refuses_a_malicious_model_folder(tmp_path, capsys):
    marker = tmp_path / "ran"
    model = tmp_path / "build"
    (model / "ablation" / "fold1").mkdir(parents=True)
    (model / "ablation" / "folds.json").write_text(json.dumps({"folds": [1]}))
    (model / "ablation" / "fold1" / "selected.json").write_text(
        json.dumps({"shape": "alexnet-depth.pt", "weight": "alexnet-depth.pt"})
    )
    _malicious(model / "ablation" / "fold1" / "alexnet-depth.pt", marker)
    params = REPO / "params.yaml"
    (tmp_path / "captures").mkdir()
    assert main(["stream", str(tmp_path / "captures"), "--model", str(model), "--params", str(params)]) == 2
    err = capsys.readouterr().err
    assert "alexnet-depth.pt holds more than tensors and plain data" in err and "Traceback" not in err
    assert not marker.exists()


@pytest.mark.parametrize(
    "content, problem",
    [
        (b"not a zip and not a pickle", "cannot be read"),
        (None, "holds a list"),
    ],
)
def test_unreadable_or_foreign_checkpoints_are_clear_errors(tmp_path, content, problem):
    path = tmp_path / "c.pt"
    if content is None:
        torch.save([1, 2], path)
    else:
        path.write_bytes(content)
    with pytest.raises(CpdynError, match=problem):
        load_checkpoint(path)
    with pytest.raises(CpdynError, match="does not exist"):
        load_checkpoint(tmp_path / "missing.pt")


def test_selected_json_cannot_point_outside_its_folder(tmp_path):
    abl = tmp_path / "ablation"
    abl.mkdir()
    (abl / "selected.json").write_text(json.dumps({"shape": "../elsewhere.pt"}))
    with pytest.raises(CpdynError, match="selected.json.*names '../elsewhere.pt'"):
        fc.load_extractors(abl)


class _Counter:
    """A stand-in for a module or optimiser: its state is one number."""

    def __init__(self):
        self.n = 0

    def state_dict(self):
        return {"n": self.n}

    def load_state_dict(self, state):
        self.n = state["n"]


def test_a_training_run_saves_every_epoch_and_resumes_after_the_last(tmp_path):
    from cpdyn.checkpoints import TrainingRun

    def train(epochs, counter, params, stop_after=None):
        ran = []
        run = TrainingRun(path, params, {"model": counter}, epochs, progress=False)
        for epoch in run.epochs():
            counter.n += 10
            ran.append(epoch)
            run.end_epoch(epoch, {"epoch": epoch, "n": counter.n})
            if stop_after is not None and epoch >= stop_after:
                break
        return ran, run.history

    path, params = tmp_path / "run.pt", {"lr": 0.1}
    ran, history = train(5, _Counter(), params, stop_after=2)
    assert ran == [1, 2] and [r["n"] for r in history] == [10, 20] and load_checkpoint(path)["epoch"] == 2
    ran, history = train(5, _Counter(), params)
    assert ran == [3, 4, 5] and [r["n"] for r in history] == [10, 20, 30, 40, 50]  # state restored, then 3 more
    other = _Counter()
    ran, _ = train(2, other, {"lr": 0.2})
    assert ran == [1, 2] and other.n == 20  # another run's checkpoint is not resumed


def test_a_checkpoint_not_resumed_says_what_changed(tmp_path, capfd):
    """A rerun that trains afresh names its cause: the params that differ, old and new, and the files of its code
    record that changed, came or went."""
    from cpdyn.checkpoints import params_changes

    path = tmp_path / "cell.pt"
    code = {"cpdyn/frames.py": "aaa", "cpdyn/models.py": "bbb", "cpdyn/old.py": "ccc"}
    saved = {"train": {"lr": 0.001, "epochs": 8}, "code": code, "data": "d1"}
    save_checkpoint(path, params=saved, epoch=1)
    assert resume(path, saved) is not None and capfd.readouterr().err == ""  # the same run: resumed, silently
    now = {"train": {"lr": 0.002, "epochs": 8}, "code": {**code, "cpdyn/models.py": "bbc", "cpdyn/new.py": "d"}}
    now["data"] = "d1"
    del now["code"]["cpdyn/old.py"]
    assert resume(path, now) is None
    err = capfd.readouterr().err
    assert str(path) in err and "train.lr: 0.001 -> 0.002" in err and "cpdyn/models.py changed" in err
    assert "cpdyn/frames.py" not in err and "epochs" not in err
    assert params_changes(saved, now) == [
        "cpdyn/models.py changed",
        "cpdyn/new.py is new code",
        "cpdyn/old.py is no longer code of the run",
        "train.lr: 0.001 -> 0.002",
    ]
    older = params_changes({"code": "0123abcd"}, {"code": code})  # a checkpoint of the hash-only record
    assert older == ["the code changed (written by another version of cpdyn)"]
    assert params_changes({"a": 1}, {"a": 1, "b": [2]}) == ["b is new"]
