"""Why fp32 is the reference on an AVX2 CPU: a training step in fp32 against bf16 autocast.

    python benchmarks/bench_precision.py [--backbones alexnet,resnet18] [--steps 3]

One Adam step of the default profile's cell (64 px input, batch 64, head 1024-256, pool 3, shape and
weight heads) per backbone on depth, in fp32 and under bf16 autocast, side by side in one run; the
fastest of ``--steps`` steps after a warm-up. On a CPU with AMX or AVX-512 BF16 bf16 is the faster;
elsewhere it is emulated, and ``auto`` runs fp32.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import torch

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from cpdyn.training import autocast  # noqa: E402
from cpdyn.weights import build_model  # noqa: E402


def step_seconds(backbone: str, precision: str, steps: int) -> float:
    net = build_model(backbone, "depth", {"shape": 5, "weight": 3}, "none", "1024,256", 0, "garment", "3")
    opt = torch.optim.Adam(net.parameters(), 3e-4)
    x = torch.randn(64, 1, 64, 64)
    times = []
    for _ in range(steps + 1):  # the first is the warm-up
        t = time.perf_counter()
        with autocast(precision):
            out = net(x)
            loss = sum(o.float().logsumexp(1).mean() for o in out.values())
        loss.backward()
        opt.step()
        opt.zero_grad()
        times.append(time.perf_counter() - t)
    return min(times[1:])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--backbones", default="alexnet,resnet18")
    ap.add_argument("--steps", type=int, default=3)
    args = ap.parse_args()
    cpu = torch.cpu
    print(
        f"torch {torch.__version__}, {torch.get_num_threads()} threads, capability "
        f"{torch.backends.cpu.get_cpu_capability()}, AMX {cpu._is_amx_tile_supported()}, "
        f"AVX-512 BF16 {cpu._is_avx512_bf16_supported()} (params.yaml runs fp32 on every machine)"
    )
    print("| cell (depth, batch 64, 64 px) | fp32 step | bf16 step | bf16 / fp32 |")
    print("| --- | --- | --- | --- |")
    for backbone in args.backbones.split(","):
        fp32, bf16 = step_seconds(backbone, "fp32", args.steps), step_seconds(backbone, "bf16", args.steps)
        print(f"| {backbone} | {1000 * fp32:.0f} ms | {1000 * bf16:.0f} ms | {bf16 / fp32:.2f} |")


if __name__ == "__main__":
    main()
