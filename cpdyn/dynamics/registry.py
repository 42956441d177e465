"""Step 4's dynamics models, in one place: a model is one class and one entry here.

``lstm.models`` in params.yaml names entries of ``DYNAMICS_MODELS``. Step 4 trains each named model (the
reference, the paper's LSTM, in ``cpdyn.dynamics.train``; every other on the frozen extractor's per-frame features,
``cpdyn.dynamics.motion.train_motion_model``) and saves it as ``file(folder, task)``; step 5 tests it with the frames
as recorded, shuffled and reversed, against the single frames' moving average and against the control; the
report names it by its ``title``; the streaming predictor and the explorer load it from its file.

Adding a model: write its class, in ``cpdyn.dynamics.motion`` or a module of its own (the contract,
``check_network``: a ``kind`` class attribute equal to its name, the constructor ``cls(in_features, n_classes,
hidden)``, ``forward(x [B, T, D], state) -> (logits [B, T, n], state)``; and on the built model the attributes
``in_features``, ``hidden`` and a ``norm`` that ``fit``s the training frames, ``check_built``; ``cpdyn.dynamics.motion``
has three), then one ``register(DynamicsModel(...))`` below and its name in ``lstm.models``. ``register`` checks
a class it is given at once, and a ``"module:Class"`` name when the class is first imported. A model's module is
part of step 4's code: ``checkpoints.cpdyn_sources`` counts it as imported by the loader (``LOADER``), so an edit
to it retrains the models beside the paper's LSTM and reruns the stages that load them. This module imports neither
torch nor the models: the params check (``check_models``) reads ``lstm.models`` here before any stage runs, and a
model class is imported only when it is built (``network_class``). No params section imports it, so the stages
before step 4 do not depend on it.
"""

from __future__ import annotations

import importlib
import inspect
from dataclasses import dataclass
from pathlib import Path

from cpdyn import stage_files as files
from cpdyn.errors import ParamError

LOADER = "cpdyn.dynamics.motion"  # the module that builds every registered network (``motion.build_model``)
CONSTRUCTOR = ("in_features", "n_classes", "hidden")  # a per-frame model's constructor arguments, in order
BUILT_ATTRIBUTES = ("in_features", "hidden", "norm")  # what step 4 reads off a built model (and ``norm.fit``)

# the lstm: fields a model trains with (its checkpoint hashes them, so that another model's change retrains nothing)
PAPER_PARAMS = (
    *("epochs", "batch_size", "lr", "step_size", "gamma", "window", "ce_weight", "scheme", "precision", "seed"),
)
FRAME_MODEL_PARAMS = ("seed", "sequence_hidden", "sequence_epochs", "sequence_lr", "sequence_batch_size")


@dataclass(frozen=True)
class DynamicsModel:
    """One dynamics model of step 4.

    ``name``: its name in ``lstm.models`` and its files; ``title``: what the report and the explorer call it;
    ``network``: its class, or ``"module:Class"`` (imported when built), None for the reference (the paper's
    LSTM, trained and read over windows by ``cpdyn.dynamics.train``); ``params``: the ``lstm:`` fields it trains
    with (for a per-frame model ``seed`` and the ``sequence_*`` recipe); ``control``: it reads one frame at a
    time by construction, so it is the other models' control and never counts as reading motion."""

    name: str
    title: str
    network: type | str | None
    params: tuple[str, ...]
    control: bool = False

    @property
    def reference(self) -> bool:
        """The paper's LSTM: always trained, its windows step 5's own decision."""
        return self.network is None

    def network_class(self) -> type:
        """Its class (imported from ``"module:Class"`` on first use), checked against the contract
        (``check_network``)."""
        if self.network is None or not isinstance(self.network, str):
            return self.network
        module, _, name = self.network.partition(":")
        try:
            cls = getattr(importlib.import_module(module), name)
        except (ImportError, AttributeError) as err:
            raise TypeError(f"dynamics model {self.name!r}: {self.network!r} cannot be imported ({err})") from None
        check_network(self.name, cls)
        return cls

    def file(self, folder: str | Path, task: str) -> Path:
        """Its saved model for ``task`` in a fold's (or a further seed's) folder of step 4."""
        return files.lstm_model(folder, task) if self.reference else files.motion_model(folder, self.name, task)

    def recipe(self, lstm_fields: dict) -> dict:
        """The fields of ``lstm_fields`` (``dataclasses.asdict`` of the ``lstm:`` config) it trains with, in
        their order there."""
        return {k: v for k, v in lstm_fields.items() if k in self.params}


DYNAMICS_MODELS: dict[str, DynamicsModel] = {}


def check_network(name: str, cls) -> None:
    """A registered class meets the contract of a per-frame model named ``name``: a ``kind`` class attribute
    equal to ``name`` (its files and checkpoints are looked up by it), the constructor ``(in_features,
    n_classes, hidden)`` and a ``forward``; otherwise a ``TypeError`` naming every part it lacks."""
    where = f"dynamics model {name!r} ({getattr(cls, '__module__', '?')}.{getattr(cls, '__qualname__', cls)!s})"
    if not isinstance(cls, type):
        raise TypeError(f"{where}: the network must be a class, not a {type(cls).__name__}")
    missing = []
    kind = getattr(cls, "kind", None)
    if kind != name:
        missing.append(f"a class attribute kind = {name!r} (it has {kind!r})")
    try:
        args = [p for p in inspect.signature(cls.__init__).parameters.values() if p.name != "self"]
    except (TypeError, ValueError):
        args = []
    if [p.name for p in args[: len(CONSTRUCTOR)]] != list(CONSTRUCTOR) or any(
        p.default is inspect.Parameter.empty for p in args[len(CONSTRUCTOR) :]
    ):
        missing.append(f"the constructor ({', '.join(CONSTRUCTOR)}) (it takes ({', '.join(p.name for p in args)}))")
    if not callable(getattr(cls, "forward", None)):
        missing.append("a forward(x, state) -> (logits, state)")
    if missing:
        raise TypeError(f"{where} lacks " + "; ".join(missing))


def check_built(name: str, model) -> None:
    """A built per-frame model has what step 4 reads off it (``BUILT_ATTRIBUTES``, ``norm.fit``), or a
    ``TypeError`` naming what is missing."""
    missing = [a for a in BUILT_ATTRIBUTES if not hasattr(model, a)]
    if "norm" not in missing and not callable(getattr(model.norm, "fit", None)):
        missing.append("norm.fit (to standardise by the training frames)")
    if missing:
        raise TypeError(f"dynamics model {name!r}: the built {type(model).__name__} lacks {', '.join(missing)}")


def register(model: DynamicsModel) -> DynamicsModel:
    """Add ``model`` (its name new) to ``DYNAMICS_MODELS``; returns it. A network given as a class is checked
    against the contract now (``check_network``), one given as ``"module:Class"`` when first imported."""
    if model.name in DYNAMICS_MODELS:
        raise ValueError(f"dynamics model {model.name!r} is registered already")
    if not model.name.isidentifier():
        raise ValueError(f"dynamics model {model.name!r}: a name is one word (letters, digits, _)")
    if isinstance(model.network, str):
        module, colon, cls = model.network.partition(":")
        if not (colon and module.split(".")[0] == "cpdyn" and cls.isidentifier()):
            raise ValueError(
                f"dynamics model {model.name!r}: network {model.network!r} must be 'cpdyn.<module>:<Class>' (a module "
                "of cpdyn, so that step 4's code fingerprint and the stages' deps cover it)"
            )
    elif model.network is not None:
        check_network(model.name, model.network)
    DYNAMICS_MODELS[model.name] = model
    return model


def network_modules() -> list[str]:
    """The modules of the networks registered by ``"module:Class"`` name (what the loader imports by name)."""
    return sorted({m.network.partition(":")[0] for m in DYNAMICS_MODELS.values() if isinstance(m.network, str)})


def get_model(name: str) -> DynamicsModel:
    """The registered model ``name``; a ``ParamError`` naming ``lstm.models`` and the known names otherwise."""
    if name not in DYNAMICS_MODELS:
        raise ParamError(f"lstm.models: no dynamics model {name!r}; the models are {', '.join(DYNAMICS_MODELS)}")
    return DYNAMICS_MODELS[name]


def check_models(models: str) -> tuple[str, ...]:
    """``lstm.models`` (``"paper,sequence,..."``) as the names of registered models, the paper's LSTM among them;
    else a ``ParamError`` with "did you mean" and the known names. The params check runs it before any stage, and
    step 4 when it starts."""
    import difflib

    from cpdyn.params_schema import split_names

    names = split_names(models)
    unknown = [m for m in names if m not in DYNAMICS_MODELS]
    if unknown or reference().name not in names:
        others = [m for m in DYNAMICS_MODELS if m != reference().name]
        near = difflib.get_close_matches(unknown[0], list(DYNAMICS_MODELS), n=1) if unknown else []
        hint = f" (did you mean {near[0]}?)" if near else ""
        raise ParamError(
            f"lstm.models {models!r}: "
            + (f"no model {unknown[0]!r}{hint}; " if unknown else "")
            + f"give {reference().name} (the paper's LSTM, the reference) and any "
            f"of {', '.join(others)}, comma-separated (cpdyn/dynamics/registry.py lists them)"
        )
    return names


def recipe_of(cfg, name: str) -> dict:
    """The ``lstm:`` fields (of the config ``cfg``) model ``name`` trains with, what its checkpoint hashes: its
    entry's ``params``, not the other models'."""
    import dataclasses

    return get_model(name).recipe(dataclasses.asdict(cfg))


def reference() -> DynamicsModel:
    return next(m for m in DYNAMICS_MODELS.values() if m.reference)


def title(name: str) -> str:
    """The report's name of model ``name`` (the name itself for one no longer registered)."""
    return DYNAMICS_MODELS[name].title if name in DYNAMICS_MODELS else name


def is_control(name: str) -> bool:
    return name in DYNAMICS_MODELS and DYNAMICS_MODELS[name].control


def control_among(names) -> str | None:
    """The control among the model names ``names`` (the frame readout), None where it did not run."""
    return next((k for k in names if is_control(k)), None)


def order_key(name: str) -> int:
    """The report's order of models: the registry's."""
    return list(DYNAMICS_MODELS).index(name) if name in DYNAMICS_MODELS else len(DYNAMICS_MODELS)


register(DynamicsModel("paper", "paper's LSTM (next feature map)", None, PAPER_PARAMS))
register(
    DynamicsModel(
        "sequence", "sequence classifier (GRU)", "cpdyn.dynamics.motion:SequenceClassifier", FRAME_MODEL_PARAMS
    )
)
register(
    DynamicsModel(
        "motion",
        "motion input (features and their change)",
        "cpdyn.dynamics.motion:MotionClassifier",
        FRAME_MODEL_PARAMS,
    )
)
register(
    DynamicsModel(
        "frame",
        "frame readout (no change inputs)",
        "cpdyn.dynamics.motion:FrameReadout",
        FRAME_MODEL_PARAMS,
        control=True,
    )
)
