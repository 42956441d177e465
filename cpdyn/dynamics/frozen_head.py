"""A frozen network's classifier for steps 4 and 5: the paper's Linear-only head folded into one affine map
(``fold_linear_head``), and with the adaptive-average pooling into one Linear on the flattened feature map
(``FrozenClassifier``), so that a window's logits cost one matrix product."""

from __future__ import annotations

import torch
from torch import nn

from cpdyn.models import GarmentNet


def fold_linear_head(head: nn.Sequential) -> nn.Module:
    """A head of Linear layers with nothing between them (the paper's) is one affine map:
    ``W = W3 W2 W1``, ``b = W3 (W2 b1 + b2) + b3``. Returns that single Linear (computed in
    float64), or the head unchanged when it has activations. For frozen inference only. The product starts from
    the first layer's weights, not from an identity of its inputs (VGG16's 25088: 5 GB in float64)."""
    if isinstance(head, nn.Linear):  # already one Linear
        return head
    layers = list(head)
    if not layers or not all(isinstance(m, nn.Linear) for m in layers):
        return head
    with torch.no_grad():
        first = layers[0]
        w = first.weight.double()
        b = first.bias.double() if first.bias is not None else torch.zeros(first.out_features, dtype=torch.float64)
        for lin in layers[1:]:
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
