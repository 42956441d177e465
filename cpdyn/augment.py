"""On-the-fly augmentation of training frames (step 3): rotation, flip, scale jitter, depth noise.

A garment can be grasped anywhere and hang at any angle; a network trained on a few drops per
garment memorises their poses. Each training batch is rotated, mirrored and zoomed by random
amounts (one affine warp per frame, ``grid_sample`` with nearest-neighbour sampling, so no
depth value is invented by blending the garment with the background) and, for depth, jittered by
noise on the garment's pixels. The draws come from a generator seeded by (seed, epoch, batch),
so a run is deterministic and a resumed run sees the same augmented batches. At zero strength
the batch is returned unchanged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F

from cpdyn.errors import ParamError


@dataclass(frozen=True)
class Augment:
    rotate_deg: float = 0.0  # uniform in [-rotate_deg, rotate_deg]
    flip: bool = False  # mirror left-right with probability 1/2
    scale: float = 0.0  # zoom factor uniform in [1 - scale, 1 + scale]
    depth_noise: float = 0.0  # std of the noise added to the garment's (non-zero) pixels of depth inputs

    def __post_init__(self):
        if self.rotate_deg < 0 or not 0 <= self.scale < 1 or self.depth_noise < 0:
            raise ParamError(
                f"augmentation needs rotate_deg >= 0, 0 <= scale < 1 and depth_noise >= 0, got {self} "
                f"(params.yaml ablation.augment_*)"
            )

    @property
    def active(self) -> bool:
        return self.rotate_deg > 0 or self.flip or self.scale > 0 or self.depth_noise > 0


def batch_generator(seed: int, epoch: int, batch: int) -> torch.Generator:
    return torch.Generator().manual_seed((int(seed) * 1_000_003 + int(epoch)) * 10_007 + int(batch))


def augment_batch(x: torch.Tensor, aug: Augment, generator: torch.Generator, depth: bool) -> torch.Tensor:
    """``x`` ``[N, C, S, S]`` (float, on the CPU or a GPU) warped and jittered per frame."""
    if not aug.active or len(x) == 0:
        return x
    n = len(x)
    angle = (torch.rand(n, generator=generator) * 2 - 1) * math.radians(aug.rotate_deg)
    zoom = 1 + (torch.rand(n, generator=generator) * 2 - 1) * aug.scale
    mirror = torch.where(torch.rand(n, generator=generator) < 0.5, -1.0, 1.0) if aug.flip else torch.ones(n)
    cos, sin = torch.cos(angle) / zoom, torch.sin(angle) / zoom
    theta = torch.zeros(n, 2, 3)
    theta[:, 0, 0], theta[:, 0, 1] = cos * mirror, -sin
    theta[:, 1, 0], theta[:, 1, 1] = sin * mirror, cos
    grid = F.affine_grid(theta.to(x.device, x.dtype), list(x.shape), align_corners=False)
    out = F.grid_sample(x, grid, mode="nearest", padding_mode="zeros", align_corners=False)
    if depth and aug.depth_noise > 0:
        noise = torch.randn(out.shape, generator=generator).to(out.device, out.dtype) * aug.depth_noise
        out = torch.where(out > 0, (out + noise).clamp(1e-3, 1.0), out)
    return (
        out.contiguous(memory_format=torch.channels_last) if x.is_contiguous(memory_format=torch.channels_last) else out
    )
