"""A dynamics model is one class and one registry entry: a toy model added through the registry alone is
trained by step 4, saved and read back, tested by step 5, named by the report and streamed."""

import dataclasses
import inspect

import numpy as np
import pytest
import torch
from torch import nn

from cpdyn import config
from cpdyn import continuous as cp
from cpdyn.ablation.train import frame_predictions
from cpdyn.dynamics import feature_cache as fc
from cpdyn.dynamics import registry
from cpdyn.dynamics import train as dy
from cpdyn.dynamics.motion import Standardise, frame_features, frame_probabilities, load_trained_models
from cpdyn.dynamics.run import write_outputs
from cpdyn.errors import ParamError
from cpdyn.evaluation import tables
from cpdyn.evaluation.pooling import pool_seeds
from cpdyn.evaluation.predict import FoldOutcome, dynamics_outcomes
from cpdyn.labels import TASK_CLASSES
from cpdyn.stream import StreamingPredictor
from tests.conftest import REPO
from tests.recipes import lstm_config
from tests.test_training import _frozen


class ToyClassifier(nn.Module):
    """Each frame's class from its standardised features through one Linear layer (no memory)."""

    kind = "toy"

    def __init__(self, in_features: int, n_classes: int, hidden: int):
        super().__init__()
        self.in_features, self.hidden = in_features, hidden
        self.norm = Standardise(in_features)
        self.out = nn.Linear(in_features, n_classes)

    def forward(self, x, state=None):
        return self.out(self.norm(x)), state


TOY = registry.DynamicsModel("toy", "toy linear readout", ToyClassifier, registry.FRAME_MODEL_PARAMS)


@pytest.fixture
def toy_registered():
    registry.register(TOY)
    yield TOY
    del registry.DYNAMICS_MODELS[TOY.name]


def test_a_model_unknown_to_the_registry_is_a_param_error_naming_the_known_ones():
    with pytest.raises(ParamError, match=r"lstm.models.*toy.*sequence, motion, frame"):
        registry.check_models("paper,toy")
    with pytest.raises(ParamError, match=r"no model 'sequnce' \(did you mean sequence\?\)"):
        registry.check_models("paper,sequnce")
    with pytest.raises(ParamError, match="give paper"):
        registry.check_models("sequence,motion")  # the reference is always trained
    assert registry.check_models(" paper, sequence ") == ("paper", "sequence")
    with pytest.raises(ParamError, match="no dynamics model 'toy'"):
        registry.get_model("toy")
    with pytest.raises(ValueError, match="registered already"):
        registry.register(registry.get_model("motion"))


def test_an_entrys_params_reach_its_trainer_by_name_and_one_it_does_not_take_is_named(tmp_path):
    from cpdyn.dynamics.motion import train_motion_model
    from cpdyn.dynamics.stacked import train_motion_stack
    from cpdyn.dynamics.train import check_trainers, trainer_arguments

    cfg = config.load("lstm", REPO / "params.yaml", {"models": "paper,sequence,motion,frame"})
    check_trainers(cfg)  # the registered entries give their trainers what they take
    recipe = registry.recipe_of(cfg, "sequence")
    assert trainer_arguments("sequence", recipe, train_motion_model) == {
        "seed": cfg.seed, "hidden": cfg.sequence_hidden, "epochs": cfg.sequence_epochs, "lr": cfg.sequence_lr,
        "batch_size": cfg.sequence_batch_size,
    }  # fmt: skip
    assert "seed" not in trainer_arguments("sequence", recipe, train_motion_stack, given=("seed",))
    # the docs' example: an lstm: field added to an entry's params that no trainer takes (here gamma, the LSTM's)
    registry.register(dataclasses.replace(TOY, params=(*registry.FRAME_MODEL_PARAMS, "gamma")))
    try:
        with pytest.raises(ParamError, match=r"'toy'.*gamma.*registry.py.*train_motion_model, which takes .*hidden"):
            check_trainers(dataclasses.replace(cfg, models="paper,toy"))
    finally:
        del registry.DYNAMICS_MODELS["toy"]


def test_a_toy_model_added_through_the_registry_is_trained_evaluated_reported_and_streamed(toy_registered, tmp_path):
    task, classes = "shape", TASK_CLASSES["shape"]
    data, net = _frozen()
    cfg = lstm_config(models="paper,toy", epochs=1, batch_size=4, lr=1e-3, sequence_epochs=3, seed=3)
    cache = {s: fc.cache_features(net, data.subset(s), "fp32", progress=False) for s in ("train", "val", "test")}

    # step 4: trained with its registry entry's recipe, saved under its file name, listed and read back
    lstm, history = dy.train_lstm(net, task, data.subset("train"), data.subset("val"), cfg, progress=False)
    motion = dy.train_motion_models(task, data, cache, cfg, tmp_path / "ck", {"code": "test"}, False)
    assert set(motion) == {"toy"} and isinstance(motion["toy"].model, ToyClassifier)
    assert TOY.file(tmp_path / "ck", task).is_file()
    # what its checkpoint hashes: its seed and the per-frame recipe, none of the paper's LSTM's fields
    assert registry.get_model("toy").recipe(dataclasses.asdict(cfg)) == {
        "seed": 3,
        "sequence_hidden": cfg.sequence_hidden,
        "sequence_epochs": 3,
        "sequence_lr": cfg.sequence_lr,
        "sequence_batch_size": cfg.sequence_batch_size,
    }
    trained = dy.TaskModels(lstm, history, motion, net, {"spec": {}}, data, cache, seeds={})
    metrics = write_outputs({task: trained}, cfg, tmp_path / "out", tmp_path)
    assert "toy_val_frame_acc" in metrics[task]
    toy = load_trained_models(tmp_path / "out", task)["toy"]
    assert isinstance(toy, ToyClassifier)
    assert all(torch.equal(a, b) for a, b in zip(toy.state_dict().values(), motion["toy"].model.state_dict().values()))

    # step 5: the toy goes through the time-order control beside the paper's LSTM
    test = data.subset("test")
    ccfg = config.ContinuousConfig(window=3, margin=0.05, patience=2, n_boot=100, precision="fp32", seed=0)
    paper_probs = dy.videos_window_probabilities(lstm, net, task, test, 3, "fp32", cache["test"])
    single = frame_predictions(net, test, "fp32")
    single = single[single.task == task]
    outcomes, frame_ok, beliefs = dynamics_outcomes(
        task, {"paper": lstm, "toy": toy}, net, test, cache["test"], paper_probs, single, ccfg
    )
    assert set(outcomes["toy"]) == {"recorded", "shuffled", "reversed", "early"}
    assert set(beliefs["model"]) == {"toy"} and len(beliefs) == sum(len(m) for m in cache["test"].values())
    seq = cp.sequence_table(paper_probs, test.videos, task, classes, ccfg.margin, ccfg.patience, ccfg.window)
    part = FoldOutcome(1, sequences={task: seq}, motion={task: outcomes}, frame_ma_ok={task: frame_ok})
    dynamics = pool_seeds({3: [part]}, ccfg)
    assert set(dynamics[task]) == {"paper", "toy"}

    # the report names it by its title, after the registry's earlier models
    table = tables.motion_table(dynamics)
    assert list(table.index.get_level_values("model")) == [registry.title("paper"), "toy linear readout"]

    # streamed frame by frame: its belief after the last frame is step 5's, from the same features
    predictor = StreamingPredictor(
        {task: net},
        {task: lstm},
        decision=ccfg,
        precision="fp32",
        segment=config.load("segment", REPO / "params.yaml"),
        motion_models={"toy": {task: toy}},
    )
    video = test.videos.video_id.iloc[0]
    frames = test.inputs[video].decode("cpu")
    updates = [predictor.push({"depth": frames[i : i + 1]}) for i in range(len(frames))]
    expected = frame_probabilities(toy, frame_features(cache["test"][video]))
    assert np.allclose(updates[-1].models["toy"][task].moving_average, expected.mean(0), atol=1e-5)


class _NoKind(nn.Module):
    def __init__(self, in_features, n_classes, hidden):
        super().__init__()

    def forward(self, x, state=None):
        return x, state


class _WrongConstructor(nn.Module):
    kind = "wrong"

    def __init__(self, n_classes, in_features):
        super().__init__()

    def forward(self, x, state=None):
        return x, state


def test_register_checks_a_models_contract_and_names_what_it_lacks():
    with pytest.raises(TypeError, match=r"'nokind'.*lacks a class attribute kind = 'nokind' \(it has None\)"):
        registry.register(registry.DynamicsModel("nokind", "t", _NoKind, registry.FRAME_MODEL_PARAMS))
    with pytest.raises(TypeError, match=r"the constructor \(in_features, n_classes, hidden\) \(it takes \(n_classes"):
        registry.register(registry.DynamicsModel("wrong", "t", _WrongConstructor, registry.FRAME_MODEL_PARAMS))
    with pytest.raises(TypeError, match=r"kind = 'other' \(it has 'toy'\)"):
        registry.register(registry.DynamicsModel("other", "t", ToyClassifier, registry.FRAME_MODEL_PARAMS))
    with pytest.raises(ValueError, match="must be 'cpdyn.<module>:<Class>'"):
        registry.register(registry.DynamicsModel("outside", "t", "mypackage.models:Net", registry.FRAME_MODEL_PARAMS))
    assert not {"nokind", "wrong", "other", "outside"} & set(registry.DYNAMICS_MODELS)  # none was registered

    class NoNorm(ToyClassifier):
        def __init__(self, in_features, n_classes, hidden):
            super().__init__(in_features, n_classes, hidden)
            del self.norm

    with pytest.raises(TypeError, match="the built NoNorm lacks norm"):
        registry.check_built("toy", NoNorm(4, 2, 3))


# the toy above, as a module of its own under another name (what a user adds beside cpdyn/dynamics/motion.py)
TOY_MODULE = (
    '"""A toy per-frame model in a module of its own (written by a test)."""\n'
    "from torch import nn\n\nfrom cpdyn.dynamics.motion import Standardise\n\n\n"
    + inspect.getsource(ToyClassifier).replace('kind = "toy"', 'kind = "toyfile"')
)


@pytest.fixture
def toy_module(tmp_path):
    """A model class in a new module of step 4's package, registered by its "module:Class" name: the file is
    written into a temporary folder added to the package's ``__path__`` (not into cpdyn/, which other test
    workers read); removed afterwards."""
    import importlib
    import sys
    import uuid

    import cpdyn.dynamics

    name = f"_toy_model_{uuid.uuid4().hex[:8]}"
    folder = tmp_path / "package"
    folder.mkdir()
    path = folder / f"{name}.py"
    path.write_text(TOY_MODULE)
    cpdyn.dynamics.__path__.append(str(folder))
    importlib.invalidate_caches()
    module = f"cpdyn.dynamics.{name}"
    entry = registry.register(
        registry.DynamicsModel("toyfile", "toy file", f"{module}:ToyClassifier", registry.FRAME_MODEL_PARAMS)
    )
    try:
        yield entry, path
    finally:
        del registry.DYNAMICS_MODELS[entry.name]
        sys.modules.pop(module, None)
        cpdyn.dynamics.__path__.remove(str(folder))


def test_a_model_in_a_module_of_its_own_is_step_4_code_and_an_edit_to_it_retrains_it(toy_module, tmp_path):
    from cpdyn.checkpoints import code_files, cpdyn_sources, result_sources, resume
    from cpdyn.dynamics.motion import train_motion_model

    entry, path = toy_module
    # the loader builds it: its module is in step 4's code record and in the code of the stages that load it
    assert path in cpdyn_sources("cpdyn.dynamics.train") and path in result_sources("cpdyn.dynamics.train")
    assert path in cpdyn_sources("cpdyn.dynamics.run") and path in cpdyn_sources("cpdyn.evaluation.run")
    assert path not in cpdyn_sources("cpdyn.ablation.run")  # step 3 never loads it

    gen = torch.Generator().manual_seed(0)
    videos = {f"v{i}": torch.randn(6, 4, generator=gen) for i in range(4)}
    data = (videos, {v: i % 5 for i, v in enumerate(videos)})
    checkpoint = tmp_path / "toyfile_shape.pt"

    def train(epochs):
        params = {"code": code_files(*result_sources("cpdyn.dynamics.train"))}
        model, history, _ = train_motion_model(
            "toyfile", "shape", data, data, hidden=3, epochs=epochs, lr=0.01, batch_size=2, seed=1,
            checkpoint=checkpoint, run_params={"kind": "toyfile", "task": "shape", **params}, progress=False,
        )  # fmt: skip
        return model, history, params

    model, history, params = train(2)
    assert type(model).__module__ == f"cpdyn.dynamics.{path.stem}" and model.kind == "toyfile" and len(history) == 2
    assert resume(checkpoint, {"kind": "toyfile", "task": "shape", **params}) is not None  # resumable as it is
    path.write_text(
        TOY_MODULE.replace("nn.Linear(in_features, n_classes)", "nn.Linear(in_features, n_classes, bias=False)")
    )
    edited = {"code": code_files(*result_sources("cpdyn.dynamics.train"))}
    assert edited != params
    assert resume(checkpoint, {"kind": "toyfile", "task": "shape", **edited}) is None  # the edit invalidates it
