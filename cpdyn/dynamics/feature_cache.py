"""The frozen extractor of step 3 as steps 4 and 5 and the streaming predictor use it: the networks step 3
selected (``selected.json``), frozen, their inputs, and their feature maps computed once per frame (the
feature cache every step-4 model trains on and every step-5 model is tested on)."""

from __future__ import annotations

from pathlib import Path

import torch

from cpdyn import stage_files as files
from cpdyn.dynamics.frozen_head import fold_linear_head
from cpdyn.frames import Frames, VideoSet, load_videos, model_input
from cpdyn.models import GarmentNet, load_model
from cpdyn.progress import bar
from cpdyn.training import autocast, device_of


def load_extractors(ablation_dir, tasks=None) -> dict[str, tuple[GarmentNet, dict]]:
    """The frozen extractor (and its classifier) per task, as step 3 selected them; a network
    shared by both tasks (joint heads) is loaded once."""
    selected = files.read_selected(ablation_dir)
    loaded: dict[str, tuple[GarmentNet, dict]] = {}
    out = {}
    for task, name in selected.items():
        if tasks is not None and task not in tasks:
            continue
        if name not in loaded:
            loaded[name] = load_model(Path(ablation_dir) / name)
        out[task] = loaded[name]
    return out


def freeze(net: GarmentNet, fold_head: bool = True) -> GarmentNet:
    """Freeze the step-3 network for steps 4-5 (in place; weights in channels_last). With
    ``fold_head``, Linear-only heads (the paper's) become the single Linear they compute
    (``fold_linear_head``): the same function, a fraction of the work per window."""
    net.eval()
    for p in net.parameters():
        p.requires_grad_(False)
    net.to(
        memory_format=torch.channels_last
    )  # the trunk's weights as its inputs: 1.3x (fp32) to 3x (bf16) faster on a CPU
    if fold_head:
        net.heads = torch.nn.ModuleDict({t: fold_linear_head(h) for t, h in net.heads.items()})
    return net


@torch.no_grad()
def feature_maps(net: GarmentNet, frames: Frames | torch.Tensor, precision: str, batch_size: int = 64) -> torch.Tensor:
    """The frozen trunk's feature maps ``[T, C, h, w]`` (float32, channels_last: a window stacked
    from them reaches the LSTM's feature-major layout by contiguous copies) for one video's frames."""
    out = []
    device = device_of(net)
    for i in range(0, len(frames), batch_size):
        x = model_input(frames[i : i + batch_size], device).contiguous(memory_format=torch.channels_last)
        with autocast(precision, device):
            out.append(net.features(x).float())
    return torch.cat(out).contiguous(memory_format=torch.channels_last)


def cache_features(net: GarmentNet, data: VideoSet, precision: str, progress: bool = True) -> dict[str, torch.Tensor]:
    """Feature maps of every video of ``data``, computed once per frame."""
    return {
        v: feature_maps(net, data.inputs[v], precision)
        for v in bar(data.videos["video_id"], desc="feature cache", unit="video", progress=progress)
    }


def extractor_videos(net: GarmentNet, videos_csv, segment_dir, split_csv) -> VideoSet:
    """Every imported video as ``net``'s input, with the split step 3 saved (``split.csv``)."""
    return load_videos(videos_csv, segment_dir, net.modality, split_csv=split_csv, depth_input=net.depth_input)
