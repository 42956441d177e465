"""Networks of steps 3 and 4: torchvision backbones adapted to depth, the paper's classifier, the LSTM.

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

Weights (``weights=``): ``none`` (random initialisation, the whole network trains: a
deviation from the paper, which froze ImageNet features; frozen *random* features make no
sense), ``imagenet`` (torchvision's weights API, read from ``$TORCH_HOME``; the trunk is
frozen as in the paper, only the new first conv and the classifier train), or a path to a
state dict (torchvision layout of that backbone, or a saved ``GarmentNet``).
"""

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
from cpdyn.lstm_kernel import gemm_dtype, kernel_weights, window_lstm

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
    name, conv = next((n, m) for n, m in features.named_modules() if isinstance(m, nn.Conv2d))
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


def parse_pool(pool) -> str:
    """``backbone`` (torchvision's pooling: AlexNet 6 x 6, VGG16 7 x 7) or a side such as ``3``."""
    text = str(pool).strip()
    if text == "backbone" or (text.isdigit() and 1 <= int(text) <= 15):
        return text
    raise CpdynError(
        f"pool {pool!r}: use backbone (torchvision's 6x6 / 7x7) or a side from 1 to 15 (params.yaml ablation.pool)"
    )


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
        return self.features[0]


def fold_linear_head(head: nn.Sequential) -> nn.Module:
    """A head of Linear layers with nothing between them (the paper's) is one affine map:
    ``W = W3 W2 W1``, ``b = W3 (W2 b1 + b2) + b3``. Returns that single Linear (computed in
    float64), or the head unchanged when it has activations. For frozen inference only."""
    if isinstance(head, nn.Linear):  # already one Linear
        return head
    layers = list(head)
    if not layers or not all(isinstance(m, nn.Linear) for m in layers):
        return head
    with torch.no_grad():
        w = torch.eye(layers[0].in_features, dtype=torch.float64)
        b = torch.zeros(layers[0].in_features, dtype=torch.float64)
        for lin in layers:
            lw = lin.weight.double()
            w, b = lw @ w, lw @ b + (lin.bias.double() if lin.bias is not None else 0.0)
        folded = nn.Linear(w.shape[1], w.shape[0])
        folded.weight.copy_(w.float())
        folded.bias.copy_(b.float())
    folded.requires_grad_(False)
    return folded


class FrozenClassifier(nn.Module):
    """A frozen network's pooling and Linear-only head as the one Linear they compute on the
    flattened feature map: adaptive average pooling is linear too, so ``pool -> flatten -> W`` is
    ``flatten -> W P`` with P the pooling matrix. For feature maps of ``map_shape`` (C, h, w) only;
    the same logits as ``GarmentNet.classify`` (tested), without the pooling's cost per window."""

    def __init__(self, pool: nn.Module, head: nn.Linear, map_shape: tuple[int, int, int]):
        super().__init__()
        c, h, w = map_shape
        device = head.weight.device
        with torch.no_grad():
            basis = torch.eye(h * w, dtype=torch.float64, device=device).view(h * w, 1, h, w)
            pooling = pool(basis).reshape(h * w, -1).T  # [pooled positions, h*w]
            weight = head.weight.double().view(head.out_features, c, -1) @ pooling
        self.linear = nn.Linear(c * h * w, head.out_features, device=device)
        with torch.no_grad():
            self.linear.weight.copy_(weight.reshape(head.out_features, -1).float())
            self.linear.bias.copy_(head.bias)
        self.requires_grad_(False)

    def forward(self, feature_map: torch.Tensor) -> torch.Tensor:
        return self.linear(torch.flatten(feature_map, 1))


def frozen_classifier(net: GarmentNet, task: str, map_shape: tuple[int, int, int]) -> nn.Module:
    """``task``'s classifier of the frozen ``net`` on feature maps of ``map_shape``: a
    ``FrozenClassifier`` when the head is Linear-only and the pooling adaptive-average, else
    ``net.classify`` itself (a head with ReLU/dropout does not fold)."""
    head = fold_linear_head(net.heads[task])
    if isinstance(head, nn.Linear) and isinstance(net.pool, nn.AdaptiveAvgPool2d):
        return FrozenClassifier(net.pool, head, map_shape)
    return _Classify(net, task)


class _Classify(nn.Module):
    def __init__(self, net: GarmentNet, task: str):
        super().__init__()
        self.net, self.task = net, task

    def forward(self, feature_map: torch.Tensor) -> torch.Tensor:
        return self.net.classify(feature_map, self.task)


def imagenet_state_dict(backbone: str, progress: bool = True) -> dict:
    """torchvision's ImageNet weights of ``backbone`` through its weights API.

    torchvision reads ``$TORCH_HOME/hub/checkpoints/<file>`` and downloads only when the file is
    missing; offline, a missing file raises a ``CpdynError`` that says where to put it."""
    import torchvision

    weights = torchvision.models.get_model_weights(backbone).DEFAULT
    target = Path(torch.hub.get_dir()) / "checkpoints" / os.path.basename(weights.url)
    try:
        return weights.get_state_dict(progress=progress, check_hash=False)
    except Exception as err:  # URLError, timeouts, HTTP errors: all mean "not here and not reachable"
        raise CpdynError(
            f"ImageNet weights for {backbone} are not in {target} and could not be downloaded ({type(err).__name__}: "
            f"{err}). "
            f"Download {weights.url} on a machine with network access and copy it to {target} "
            f"(or set TORCH_HOME), or set the weights param to a local state-dict path, or to none."
        ) from err


def _read_state_dict(path: Path) -> dict:
    if not path.is_file():
        raise CpdynError(
            f"weights file {path} does not exist: give a state-dict .pth path, imagenet or none (params.yaml)"
        )
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:
        raise CpdynError(
            f"weights file {path} is not a readable PyTorch state dict ({err}); save one with "
            "torch.save(model.state_dict(), path)"
        ) from err
    if isinstance(state, dict) and "model" in state and isinstance(state["model"], dict):
        state = state["model"]  # a cpdyn checkpoint
    if not isinstance(state, dict):
        raise CpdynError(f"weights file {path} holds a {type(state).__name__}, not a state dict")
    return state


def load_backbone_weights(net: GarmentNet, weights: str, progress: bool = True) -> bool:
    """Load ``weights`` into ``net``'s trunk; returns True when pretrained weights were loaded.

    A torchvision state dict (keys like ``features.0.weight`` or ``layer1.0.conv1.weight``) fills
    the trunk; for depth, the 3-channel first conv of that dict is skipped (the 1-channel conv is
    new, as in the paper). A saved ``GarmentNet`` state dict fills the trunk and any matching heads.
    """
    if weights in (None, "", "none"):
        return False
    entry = get_backbone(net.backbone)
    if weights == "imagenet" and not entry.torchvision:
        raise CpdynError(
            f"there are no ImageNet weights of {net.backbone} (a network of cpdyn's own): set ablation.weights to "
            "none, or to the path of a saved cpdyn state dict"
        )
    if weights == "imagenet":
        state, source = imagenet_state_dict(net.backbone, progress), f"torchvision ImageNet weights of {net.backbone}"
    else:
        state, source = _read_state_dict(Path(weights)), str(weights)
    if any(k.startswith(("features.", "heads.")) for k in state) and any(k.startswith("heads.") for k in state):
        own = net.state_dict()
        picked = {k: v for k, v in state.items() if k in own and own[k].shape == v.shape}
        missing = sorted(k for k in own if k.startswith("features.") and k not in picked)
        if missing:
            raise CpdynError(
                f"{source}: a cpdyn {net.backbone}/{net.modality} state dict was expected; {len(missing)} trunk "
                f"tensors are missing or differ in shape, e.g. {missing[0]}"
            )
        net.load_state_dict(picked, strict=False)
        return True
    if not entry.torchvision:
        raise CpdynError(
            f"{source} is not a cpdyn {net.backbone}/{net.modality} state dict (keys features.* and heads.*): save "
            "one with torch.save(net.state_dict(), path)"
        )
    tv = _torchvision_model(net.backbone)
    tv_state = tv.state_dict()
    unknown = sorted(set(state) - set(tv_state))
    lacking = sorted(set(tv_state) - set(state))
    if unknown or lacking:
        example = (unknown or lacking)[0]
        raise CpdynError(
            f"{source} is not a torchvision {net.backbone} state dict ({len(unknown)} unexpected and {len(lacking)} "
            f"missing keys, e.g. {example!r}); "
            f"save one with torch.save(torchvision.models.{net.backbone}().state_dict(), path)"
        )
    for k, v in state.items():
        if tv_state[k].shape != v.shape:
            raise CpdynError(
                f"{source}: tensor {k} has shape {tuple(v.shape)}, torchvision {net.backbone} expects "
                f"{tuple(tv_state[k].shape)}"
            )
    if net.modality == "depth":
        state = {k: v for k, v in state.items() if not k.startswith(entry.first_conv)}
    tv.load_state_dict(state, strict=False)
    features, _, _ = _trunk(net.backbone, tv, "rgb", "backbone", "torchvision")
    trunk_state = features.state_dict()
    if net.modality == "depth":
        trunk_state = {k: v for k, v in trunk_state.items() if not k.startswith("0.")}
    net.features.load_state_dict(trunk_state, strict=False)
    return True


def freeze_pretrained_trunk(net: GarmentNet) -> None:
    """The paper's fine-tuning: only the new first conv (depth) and the classifier heads train."""
    for p in net.features.parameters():
        p.requires_grad_(False)
    if net.modality == "depth":
        for p in net.first_conv().parameters():
            p.requires_grad_(True)


def build_model(
    backbone: str,
    modality: str,
    tasks: dict[str, int],
    weights: str,
    head: str,
    seed: int,
    depth_input: str,
    pool: str,
    progress: bool = True,
) -> GarmentNet:
    """A seeded ``GarmentNet``; pretrained ``weights`` freeze the trunk as in the paper."""
    torch.manual_seed(seed)
    net = GarmentNet(backbone, modality, tasks, head, depth_input, pool, stem_for(weights))
    if load_backbone_weights(net, weights, progress):
        freeze_pretrained_trunk(net)
    return net


class FeatureLSTM(nn.Module):
    """Predicts the next frame's feature map from a window of feature maps (the paper's LSTM).

    A window ``[B, T, C, H, W]`` is viewed as ``[time=T, batch=B*C, H*W]``: every channel is one
    sequence of ``H*W`` features, as the original code treats AlexNet's 256 channels as the batch.
    One LSTM layer with input and hidden size ``H*W`` (225 at 256 x 256); the last output goes
    through ReLU and back to ``[B, C, H, W]``.

    ``kernel``: ``torch`` runs ``nn.LSTM`` itself (the original code; cuDNN on a GPU); ``window``
    runs the same layer, with the same parameters, through ``window_lstm`` (hand-written backward,
    bf16 matrix products under bf16 autocast), several times faster on a CPU, with torch's eager
    elementwise kernels; ``fused`` is ``window`` with the elementwise work of each step in one
    pass of the compiled cell (``lstm_kernel.fused_cell``; ``window`` where no C compiler is
    found); ``auto`` picks ``fused`` on a CPU and ``torch`` elsewhere.
    """

    KERNELS = ("auto", "torch", "window", "fused")
    CHUNK_ELEMENTS = 1 << 21  # gate elements per window_lstm call

    def __init__(self, map_hw: int, kernel: str = "auto"):
        super().__init__()
        if kernel not in self.KERNELS:
            raise CpdynError(f"LSTM kernel {kernel!r}: use one of {', '.join(self.KERNELS)}")
        self.map_hw = map_hw
        self.kernel = kernel
        self.lstm = nn.LSTM(map_hw, map_hw, num_layers=1)

    def step_weights(self, dtype: torch.dtype = torch.float32) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(W_ih, W_hh, b_ih + b_hh)`` in ``lstm_recurrence``'s gate order (i, f, o, g), the weight
        matrices in ``dtype`` and the bias as a float32 column, for inference outside ``forward``
        (a stream projects each frame once and reuses the projection in every window)."""
        with torch.no_grad():
            return kernel_weights(
                self.lstm.weight_ih_l0, self.lstm.weight_hh_l0, self.lstm.bias_ih_l0, self.lstm.bias_hh_l0, dtype
            )

    def forward(self, windows: torch.Tensor, kernel: str | None = None) -> torch.Tensor:
        b, t, c, h, w = windows.shape
        if h * w != self.map_hw:
            raise ValueError(f"feature maps of {h}x{w} do not match the LSTM's size {self.map_hw}")
        kernel = kernel or self.kernel
        if kernel == "auto":
            kernel = "fused" if windows.device.type == "cpu" else "torch"
        if kernel == "torch":
            seq = windows.permute(1, 0, 2, 3, 4).reshape(t, b * c, h * w)
            out, _ = self.lstm(seq)
            return torch.relu(out[-1]).reshape(b, c, h, w)
        # feature-major [H*W, T, b*C] per chunk of b windows (column j*C + c: channel c of window
        # j); chunks bound the kernel's float32 gate arrays [4H, T, b*C] at any batch size
        dtype = gemm_dtype(windows)
        step = max(1, self.CHUNK_ELEMENTS // (4 * h * w * c))
        out = []
        for chunk in windows.split(step):
            n = len(chunk)
            x = torch.empty((h * w, t, n * c), dtype=dtype, device=windows.device)
            x.view(h, w, t, n, c).copy_(chunk.permute(3, 4, 1, 0, 2))  # one pass: layout and dtype
            last = window_lstm(x, self.lstm, fused=kernel == "fused")
            out.append(torch.relu(last).view(h, w, n, c).permute(2, 3, 0, 1))
        return out[0] if len(out) == 1 else torch.cat(out)


def window_loss(
    pred_maps: torch.Tensor,
    target_maps: torch.Tensor,
    logits: torch.Tensor,
    labels: torch.Tensor,
    ce_weight: float,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The paper's loss per window, averaged over the windows of a batch:
    ``sum-MSE(predicted, features of frame t+3) + 1000 * CE(classifier(predicted), label)``.

    Returns (loss, sum-MSE per window, CE per window), both averaged over the batch. With one
    window per batch this is exactly the original ``mse(reduction='sum') + 1000 * criterion``.
    """
    b = pred_maps.shape[0]
    sum_mse = (pred_maps.float() - target_maps.float()).pow(2).reshape(b, -1).sum(1).mean()
    ce = nn.functional.cross_entropy(logits.float(), labels)
    return sum_mse + ce_weight * ce, sum_mse, ce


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
        spec.get("depth_input", "paper"),
        spec.get("pool", "backbone"),
        spec.get("stem", stem_for(spec.get("weights", "none"))),
    )
