"""The networks of step 3: torchvision backbones (and cpdyn's compact CNN) adapted to depth, with the paper's
classifier; the registry of backbones (``get_backbone``, ``register_backbone``).

``GarmentNet`` splits a torchvision backbone into the parts the study uses separately:

* ``features``: the convolutional trunk, giving the feature map (AlexNet: 256 x 15 x 15 at 256 x 256);
* ``pool``: the backbone's own adaptive average pooling (AlexNet 6 x 6, VGG16 7 x 7, ResNet18 1 x 1);
* ``heads``: one classifier per task (``shape``, ``weight``), the paper's by default: three Linear
  layers ``in -> 9216 -> 512 -> n`` with no ReLU and no dropout.

The stem (``stem_for``): under random initialisation (``weights: none``) a backbone's depth and RGB
networks are one architecture and differ only in the first convolution's input channels (``shared``): the
depth stem of the original code, ``Conv2d(1, 64, kernel_size=7, stride=2, padding=3, bias=False)`` for
all three backbones alike, with 3 input channels for RGB. With pretrained weights (``torchvision``, the
paper's frozen trunk) RGB keeps the backbone's own first convolution, whose ImageNet weights it loads, and
depth gets the new 1-channel one.

Weights (``weights=``, ``cpdyn.weights.build_model``): ``none`` (random initialisation, the whole network trains: a
deviation from the paper, which froze ImageNet features; frozen *random* features make no
sense), ``imagenet`` (torchvision's weights API, read from ``$TORCH_HOME``; the trunk is
frozen as in the paper, only the new first conv and the classifier train), or a path to a
state dict (torchvision layout of that backbone, or a saved ``GarmentNet``).

The frozen classifier of steps 4-5 is ``cpdyn.dynamics.frozen_head``; the paper's LSTM ``cpdyn.dynamics.paper_lstm``."""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import torch
from torch import nn

from cpdyn.config import head_widths
from cpdyn.errors import CpdynError
from cpdyn.params_schema import parse_pool

MODALITIES = ("depth", "rgb")


STEMS = ("shared", "torchvision")


PAPER_HIDDEN = (9216, 512)


Trunk = tuple[nn.Sequential, nn.Module, int]  # a backbone's features, their pooling, the pooled feature count


def depth_first_conv() -> nn.Conv2d:
    return nn.Conv2d(1, 64, kernel_size=7, stride=2, padding=3, bias=False)


def stem_for(weights: str) -> str:
    """The stem a network of ``weights`` has: ``shared`` (depth and RGB one architecture, the first conv's
    input channels apart) under random initialisation, ``torchvision`` (RGB keeps the stem its pretrained
    weights were trained with) when weights are loaded."""
    return "shared" if weights in (None, "", "none") else "torchvision"


def with_input_channels(features: nn.Module, channels: int) -> nn.Module:
    """``features`` with its first convolution rebuilt for ``channels`` input channels (the same kernel,
    stride, padding, width and bias; new weights from torch's generator)."""
    name = first_conv_name(features)
    conv = features.get_submodule(name)
    wider = nn.Conv2d(
        channels,
        conv.out_channels,
        conv.kernel_size,
        stride=conv.stride,
        padding=conv.padding,
        dilation=conv.dilation,
        groups=conv.groups,
        bias=conv.bias is not None,
    )
    parent, _, leaf = name.rpartition(".")
    setattr(features.get_submodule(parent) if parent else features, leaf, wider)
    return features


def make_head(in_features: int, n_classes: int, head: str) -> nn.Sequential:
    """The classifier: ``paper`` (Linear in->9216->512->n, nothing between), ``relu-dropout``
    (the same sizes with torchvision's ReLU + Dropout(0.5) between), or comma-separated hidden
    sizes of a Linear-only head, e.g. ``"1024,256"``."""
    widths = head_widths(head)
    if widths is None:
        hidden, act = PAPER_HIDDEN, head == "relu-dropout"
    else:
        hidden, act = widths, False
    layers: list[nn.Module] = []
    width = in_features
    for h in hidden:
        layers.append(nn.Linear(width, h))
        if act:
            layers += [nn.ReLU(inplace=True), nn.Dropout(0.5)]
        width = h
    layers.append(nn.Linear(width, n_classes))
    return nn.Sequential(*layers)


def _torchvision_model(backbone: str) -> nn.Module:
    import torchvision  # here, not at the top: 1.5 s of a stream's start-up, needed by torchvision's backbones only

    return torchvision.models.get_model(backbone, weights=None)


def _pooling(pool: str, default: nn.Module) -> tuple[nn.Module, int]:
    """``pool``'s adaptive average pooling (``default``, the backbone's own, for ``backbone``) and its side."""
    pooling = default if pool == "backbone" else nn.AdaptiveAvgPool2d(int(pool))
    return pooling, pooling.output_size if isinstance(pooling.output_size, int) else pooling.output_size[0]


def features_trunk(tv: nn.Module, modality: str, pool: str, *, channels: int) -> Trunk:
    """AlexNet's and VGG16's trunk: torchvision's ``features`` (first conv new for depth) and its pooling.

    A small input's trunk output is a few cells (AlexNet on depth at 64 px: 3 x 3); pooling it up to
    torchvision's 6 x 6 only copies each cell, so a side of its own (``pool``) keeps the head small."""
    features = tv.features
    if modality == "depth":
        features[0] = depth_first_conv()
    pooling, side = _pooling(pool, tv.avgpool)
    return features, pooling, channels * side * side


def resnet_trunk(tv: nn.Module, modality: str, pool: str) -> Trunk:
    """ResNet18's trunk: every layer before its fully connected one (first conv new for depth), its own
    global pooling (``pool`` is not used: the map is 512 x 1 x 1 after it)."""
    if modality == "depth":
        tv.conv1 = depth_first_conv()
    features = nn.Sequential(tv.conv1, tv.bn1, tv.relu, tv.maxpool, tv.layer1, tv.layer2, tv.layer3, tv.layer4)
    return features, tv.avgpool, tv.fc.in_features


def compact_trunk(tv: None, modality: str, pool: str, *, widths: tuple[int, int, int, int]) -> Trunk:
    """A batch-norm CNN of cpdyn's own for small inputs: a 3x3 stride-2 stem, then three blocks of a 3x3
    convolution, batch norm, ReLU and 2x2 max pooling; at 64 px its map is ``widths[-1]`` x 4 x 4 (about 12 M
    multiply-adds a depth frame with the default widths, a thirtieth of AlexNet's on depth here); pooled to
    1 x 1 for ``backbone``."""
    stem, *blocks = widths
    layers: list[nn.Module] = [
        nn.Conv2d(1 if modality == "depth" else 3, stem, 3, stride=2, padding=1, bias=False),
        nn.BatchNorm2d(stem),
        nn.ReLU(inplace=True),
    ]
    width = stem
    for w in blocks:
        layers += [nn.Conv2d(width, w, 3, padding=1, bias=False), nn.BatchNorm2d(w), nn.ReLU(inplace=True)]
        layers.append(nn.MaxPool2d(2))
        width = w
    pooling, side = _pooling(pool, nn.AdaptiveAvgPool2d(1))
    return nn.Sequential(*layers), pooling, widths[-1] * side * side


@dataclass(frozen=True)
class Backbone:
    """One backbone step 3 can train, and all that is particular to it.

    ``trunk(tv, modality, pool) -> (features, pooling, pooled feature count)`` builds the convolutional trunk
    for ``modality``, from ``tv`` (the torchvision model, with its weights where loaded) when
    ``torchvision`` is set, else from nothing (``tv`` is None). ``torchvision``: built by
    ``torchvision.models.get_model(name)``, so its ImageNet weights come through torchvision's weights API
    and a torchvision state dict of it loads; ``first_conv``: the prefix of that state dict's first
    convolution, left out for depth (its 1-channel conv is new, as in the paper)."""

    name: str  # as params.yaml's ablation.backbones and ablation.extractors name it
    title: str  # as Tables 1 and 2 and the reports name it
    trunk: Callable[[nn.Module | None, str, str], Trunk]
    torchvision: bool = False
    first_conv: str = ""


BACKBONES: dict[str, Backbone] = {}


def register_backbone(entry: Backbone) -> Backbone:
    """Add ``entry`` to the backbones step 3 knows (a new backbone is its trunk function and this one call)."""
    if entry.name in BACKBONES:
        raise ValueError(f"a backbone {entry.name!r} is registered already")
    if entry.torchvision and not entry.first_conv:
        raise ValueError(f"backbone {entry.name!r}: a torchvision backbone names its first conv's state-dict prefix")
    BACKBONES[entry.name] = entry
    return entry


def get_backbone(name: str) -> Backbone:
    """The registry's entry of ``name``; a ``CpdynError`` names the known ones."""
    if name not in BACKBONES:
        raise CpdynError(f"backbone {name!r} is not one of {', '.join(BACKBONES)} (params.yaml ablation.backbones)")
    return BACKBONES[name]


def backbone_names() -> tuple[str, ...]:
    return tuple(BACKBONES)


def code_record(name: str) -> dict[str, str]:
    """What of this module a network of backbone ``name`` runs, for a checkpoint's code record
    (``checkpoints.code_files``): the module without the trunk functions and the ``register_backbone`` calls of
    the registered backbones (every network runs the rest), and ``name``'s own entry and trunk function. So an
    edit to one backbone's trunk, or a new backbone, retrains the cells of that backbone only (an edit to a
    trunk function two entries share retrains both)."""
    import ast
    import inspect

    from cpdyn.checkpoints import digest_without, text_digest

    def trunk_function(entry: Backbone):
        return entry.trunk.func if isinstance(entry.trunk, partial) else entry.trunk

    source = Path(__file__).read_text()
    own_module = {f.__name__ for f in map(trunk_function, BACKBONES.values()) if f.__module__ == __name__}
    cut = []
    for node in ast.parse(source).body:
        registers = (
            isinstance(node, ast.Expr)
            and isinstance(node.value, ast.Call)
            and getattr(node.value.func, "id", None) == register_backbone.__name__
        )
        if registers or (isinstance(node, ast.FunctionDef) and node.name in own_module):
            cut.append(node)
    entry = get_backbone(name)
    trunk = trunk_function(entry)
    bound = (entry.trunk.args, sorted(entry.trunk.keywords.items())) if isinstance(entry.trunk, partial) else ()
    own = "\n".join(
        [repr((entry.name, entry.title, entry.torchvision, entry.first_conv, bound)), inspect.getsource(trunk)]
    )
    return {"cpdyn/models.py": digest_without(source, cut), f"cpdyn/models.py:{name}": text_digest(own)}


# the paper's three through torchvision's registry, then cpdyn's compact CNNs: the widths of the stride-2 stem
# and of its three 3x3 conv blocks
register_backbone(Backbone("alexnet", "AlexNet", partial(features_trunk, channels=256), True, "features.0."))


register_backbone(Backbone("vgg16", "VGG16", partial(features_trunk, channels=512), True, "features.0."))


register_backbone(Backbone("resnet18", "ResNet18", resnet_trunk, True, "conv1."))


register_backbone(Backbone("compact", "compact CNN", partial(compact_trunk, widths=(24, 32, 48, 48))))


register_backbone(Backbone("compact-wide", "compact CNN, wide", partial(compact_trunk, widths=(32, 48, 64, 96))))


def _trunk(backbone: str, tv: nn.Module | None, modality: str, pool: str, stem: str) -> Trunk:
    """(features, pool, pooled feature count) of ``backbone``, first conv adapted to ``modality``: with the
    ``shared`` stem an RGB trunk is the depth trunk with a 3-channel first conv."""
    if modality not in MODALITIES:
        raise CpdynError(f"modality {modality!r} is not one of {', '.join(MODALITIES)} (params.yaml)")
    if stem not in STEMS:
        raise CpdynError(f"stem {stem!r} is not one of {', '.join(STEMS)}")
    if stem == "torchvision":
        return get_backbone(backbone).trunk(tv, modality, parse_pool(pool))
    features, pooling, n_features = get_backbone(backbone).trunk(tv, "depth", parse_pool(pool))
    if modality == "rgb":
        features = with_input_channels(features, 3)
    return features, pooling, n_features


class GarmentNet(nn.Module):
    """A backbone's trunk, its pooling and one classifier head per task."""

    def __init__(
        self,
        backbone: str,
        modality: str,
        tasks: dict[str, int],
        head: str,
        depth_input: str,
        pool: str,
        stem: str,
    ):
        super().__init__()
        self.backbone, self.modality, self.head_spec, self.pool_spec = backbone, modality, head, parse_pool(pool)
        self.depth_input = depth_input  # how its depth frames are scaled (frames.video_input)
        self.stem = stem  # shared (random init: depth and RGB alike) or torchvision (pretrained): stem_for
        self.tasks = dict(tasks)
        tv = _torchvision_model(backbone) if get_backbone(backbone).torchvision else None
        self.features, self.pool, n_features = _trunk(backbone, tv, modality, self.pool_spec, stem)
        self.heads = nn.ModuleDict({t: make_head(n_features, n, head) for t, n in self.tasks.items()})

    @property
    def in_channels(self) -> int:
        return 1 if self.modality == "depth" else 3

    def classify(self, feature_map: torch.Tensor, task: str) -> torch.Tensor:
        """Logits of ``task`` from feature maps ``[B, C, H, W]`` (pooling, flatten, head)."""
        return self.heads[task](torch.flatten(self.pool(feature_map), 1))

    def forward(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        fmap = self.features(x)
        return {t: self.classify(fmap, t) for t in self.heads}

    def first_conv(self) -> nn.Conv2d:
        """The trunk's first convolution, at any depth of it (``features[0]``, or MobileNet's ``features[0][0]``)."""
        return self.features.get_submodule(first_conv_name(self.features))


def first_conv_name(trunk: nn.Module) -> str:
    """The name in ``trunk`` of its first convolution (``"0"``, ``"0.0"``): the one a depth network replaces."""
    name = next((n for n, m in trunk.named_modules() if isinstance(m, nn.Conv2d)), None)
    if name is None:
        raise TypeError(f"a backbone's trunk has no convolution: {type(trunk).__name__}")
    return name


def load_model(path: str | os.PathLike) -> tuple[GarmentNet, dict]:
    """A ``GarmentNet`` saved by ``ablation.save_model`` (weights none: the saved state is complete)."""
    from cpdyn.checkpoints import load_checkpoint, load_weights
    from cpdyn.errors import CpdynError

    state = load_checkpoint(path, keys=("spec", "tasks", "model"), stage="ablation")
    spec = state["spec"]
    if not isinstance(spec, dict) or not {"backbone", "modality", "head"} <= set(spec):
        raise CpdynError(f"checkpoint {path}: its spec {spec!r} does not describe a network; dvc repro -f ablation")
    try:
        net = _net_of(spec, state["tasks"])
    except (ValueError, TypeError, KeyError) as err:
        raise CpdynError(
            f"checkpoint {path}: its spec {spec!r} is not a network cpdyn builds ({err}); dvc repro -f ablation"
        ) from None
    load_weights(net, state, path, "ablation")
    net.eval()
    return net, state


def _net_of(spec: dict, tasks) -> GarmentNet:
    return GarmentNet(
        spec["backbone"],
        spec["modality"],
        tasks,
        spec["head"],
        spec["depth_input"],
        spec["pool"],
        stem_for(spec["weights"]),  # the stem its weights gave it (``stem_for``)
    )
