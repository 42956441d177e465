"""Streaming predictor: per-frame latency at the paper's 256x256, and bf16 against fp32 agreement.

    python benchmarks/bench_stream.py [--frames 300]

Latency: AlexNet (depth, the paper's classifier 9216-9216-512, one network with a shape and a
weight head) and two LSTMs (225 features) at 256x256, random weights (latency does not depend
on them), on already-masked depth frames, this machine's cores. Four schemes side by side:
the streaming predictor (one backbone pass and one LSTM input projection per new frame) in bf16
with the trunk compiled by TorchInductor, in bf16 eager and in fp32 eager, and the naive scheme
(the window's 3 frames through the backbone at every frame, torch's LSTM, fp32). The predictor
runs with ``steady_memory=True`` (as ``cpdyn stream``: freed memory is kept for reuse, no page-fault stalls).

Agreement: the trained models of the last ``dvc repro`` (build/ablation, build/lstm), every
window of the sample's unseen test sequences, bf16 argmax against fp32 argmax, per task; and
the stream of the raw test captures (as ``cpdyn stream`` plays them) against stage 5's
decisions and window probabilities (build/continuous), eager and with the compiled trunk.
"""

from __future__ import annotations

import argparse
import collections
import sys
import time
from pathlib import Path

import numpy as np
import torch

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from cpdyn import config  # noqa: E402
from cpdyn.dynamics.paper_lstm import FeatureLSTM  # noqa: E402
from cpdyn.frames import load_videos  # noqa: E402
from cpdyn.stream import StreamingPredictor  # noqa: E402
from cpdyn.training import autocast  # noqa: E402
from cpdyn.weights import build_model  # noqa: E402

TASKS = {"shape": 5, "weight": 3}


class NaivePredictor:
    """3 backbone passes per window (the window's frames recomputed at every frame)."""

    def __init__(self, net, lstms, window=3, precision="fp32"):
        self.net, self.lstms, self.window, self.precision = net, lstms, window, precision
        self.frames = collections.deque(maxlen=window)

    @torch.no_grad()
    def push(self, x):
        self.frames.append(x)
        if len(self.frames) < self.window:
            return None
        with autocast(self.precision):
            maps = self.net.features(torch.cat(list(self.frames)).contiguous(memory_format=torch.channels_last)).float()
            return {
                t: torch.softmax(self.net.classify(lstm(maps[None], kernel="torch"), t).float(), 1)
                for t, lstm in self.lstms.items()
            }


def latency(push, frames: list[torch.Tensor]) -> tuple[float, float, float]:
    for x in frames[:10]:  # warm-up
        push(x)
    times = []
    for x in frames:
        t0 = time.perf_counter()
        push(x)
        times.append(time.perf_counter() - t0)
    ms = 1000 * np.array(times[3:])
    return float(np.median(ms)), float(np.percentile(ms, 99)), float(1000 / ms.mean())


def agreement() -> None:
    """Streaming predictor in bf16 against fp32, trained models, every window of every test sequence."""
    from cpdyn.stream import load_predictor

    predictors = {
        p: load_predictor(REPO / "build", REPO / "params.yaml", precision=p, steady_memory=True)
        for p in ("fp32", "bf16")
    }
    nets = next(iter(predictors.values())).extractors
    net = next(iter(nets.values()))
    test = load_videos(
        REPO / "build/import/videos.csv",
        REPO / "build/segment",
        net.modality,
        depth_input=net.depth_input,
        split_csv=REPO / "build/ablation/split.csv",
    ).subset("test")
    same = {t: 0 for t in nets}
    decisions = {t: 0 for t in nets}
    n = 0
    for v in test.videos.video_id:
        last = {}
        for precision, sp in predictors.items():
            sp.reset()
            ups = [sp.push({net.modality: test.inputs[v][i : i + 1].decode("cpu")}) for i in range(len(test.inputs[v]))]
            last[precision] = [u for u in ups if u.beliefs[next(iter(nets))].window_probs is not None]
        n += len(last["fp32"])
        for t in nets:
            same[t] += sum(
                int(np.argmax(a.beliefs[t].window_probs) == np.argmax(b.beliefs[t].window_probs))
                for a, b in zip(last["fp32"], last["bf16"], strict=True)
            )
            decisions[t] += int(last["fp32"][-1].beliefs[t].decision == last["bf16"][-1].beliefs[t].decision)
    print(
        f"\nStreaming bf16 against fp32, trained models of the last dvc repro, {len(test.videos)} unseen test "
        f"sequences ({n} windows):"
    )
    for t in nets:
        print(
            f"  {t:6s}: window argmax agrees on {same[t]}/{n} = {100 * same[t] / n:.1f}%; final decision on "
            f"{decisions[t]}/{len(test.videos)} sequences"
        )


def stage_agreement(compile: bool) -> None:
    """``cpdyn stream``'s path (raw captures, segmented on the fly) against stage 5's outputs."""
    import pandas as pd

    from cpdyn.stream import load_predictor, play_captures

    sequences = pd.read_csv(REPO / "build/continuous/sequences.csv")
    windows = pd.read_csv(REPO / "build/continuous/windows.csv")
    predictor = load_predictor(REPO / "build", REPO / "params.yaml", compile=compile, steady_memory=True)
    same, worst = 0, 0.0
    for video in sequences.video_id.unique():
        updates = [u for _, _, u in play_captures(predictor, REPO / "data/captures", video)]
        for r in sequences[sequences.video_id == video].itertuples():
            same += int(updates[-1].beliefs[r.task].decision == r.predicted)
            stage = windows[(windows.video_id == video) & (windows.task == r.task)].sort_values("window")
            cols = [f"p_{c}" for c in updates[-1].beliefs[r.task].classes]
            streamed = np.stack(
                [u.beliefs[r.task].window_probs for u in updates if u.beliefs[r.task].window_probs is not None]
            )
            worst = max(worst, float(np.abs(streamed - stage[cols].to_numpy()).max()))
    print(
        f"  stream ({predictor.precision}{', compiled trunk' if compile else ''}) against stage 5: decision equal on "
        f"{same}/{len(sequences)} "
        f"(sequence, task) pairs; largest window-probability difference {worst:.4f}"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--size", type=int, default=256)
    args = ap.parse_args()
    torch.manual_seed(0)
    net = build_model(
        "alexnet", "depth", TASKS, head="paper", weights="none", seed=0, depth_input="paper", pool="backbone"
    ).eval()
    side = net.features(torch.zeros(1, 1, args.size, args.size)).shape[-1]
    lstms = {t: FeatureLSTM(side * side).eval() for t in TASKS}
    frames = [torch.rand(1, 1, args.size, args.size) for _ in range(args.frames)]
    print(
        f"Streaming latency per frame, {args.size}x{args.size} depth, AlexNet + paper classifier, shape and weight, "
        f"{torch.get_num_threads()} threads, "
        f"{args.frames} frames (camera: 30 frames/s = 33.3 ms):"
    )
    for name, precision, compiled in (
        ("streaming bf16, compiled", "bf16", True),
        ("streaming bf16", "bf16", False),
        ("streaming fp32", "fp32", False),
    ):
        sp = StreamingPredictor(
            {"shape": net, "weight": net},
            lstms,
            decision=config.load("continuous", REPO / "params.yaml"),
            precision=precision,
            segment=config.load("segment", REPO / "params.yaml"),
            compile=compiled,
            steady_memory=True,
        )
        med, p99, fps = latency(lambda x, sp=sp: sp.push({"depth": x}), frames)
        print(f"  {name:26s} median {med:6.2f} ms   p99 {p99:6.2f} ms   {fps:6.1f} frames/s")
    naive = NaivePredictor(net, lstms)
    med, p99, fps = latency(naive.push, frames)
    print(f"  {'naive (3 passes/window) fp32':26s} median {med:6.2f} ms   p99 {p99:6.2f} ms   {fps:6.1f} frames/s")
    if (REPO / "build/lstm").is_dir():
        agreement()
        print(
            "\nStreaming the sample's raw test captures (segmented on the fly) against the continuous-evaluation stage:"
        )
        for compiled in (False, True):
            stage_agreement(compiled)
    else:
        print("\n(no build/lstm: run dvc repro for the bf16/fp32 agreement on trained models)")


if __name__ == "__main__":
    main()
