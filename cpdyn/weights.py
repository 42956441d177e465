"""Where a network's weights come from: a seed (``build_model``: random initialisation, the whole network
trains), torchvision's ImageNet weights through its weights API, or a local state dict (a torchvision one of
that backbone, or a saved ``GarmentNet``); pretrained weights freeze the trunk as in the paper."""

from __future__ import annotations

import os
from pathlib import Path

import torch

from cpdyn.errors import CpdynError
from cpdyn.models import GarmentNet, _torchvision_model, _trunk, first_conv_name, get_backbone, stem_for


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
    if net.modality == "depth":  # the new 1-channel conv keeps its own initialisation
        first = first_conv_name(features) + "."
        trunk_state = {k: v for k, v in trunk_state.items() if not k.startswith(first)}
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
