"""The stream at the default input, with the extractor and the models the last ``dvc repro`` chose.

    python benchmarks/bench_stream_default.py [--frames 400]

Three measurements on this machine, fp32 (``continuous.precision``), side by side with the compact CNN:

* the predictor alone: already segmented 64 px frames of the sample pushed one by one (``StreamingPredictor.push``,
  every model of step 4, on one thread as ``cpdyn stream`` runs them), frames per second, for the run's
  extractor and for a compact CNN of random weights with models of its size (latency does not depend on
  the weights);
* ``cpdyn stream`` on one video of the raw sample (PNG decoding, segmentation, the models): its start-up (the
  command's start to the first frame's belief: imports, models, the capture check) and frames per second, as
  its last line states them;
* ``cpdyn stream`` on the whole raw sample (every video one after another), the same figures.

The camera records 30 frames per second; the goal is >= 300 on the EPYC, and a start-up <= 3 s for one video.
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import time
from pathlib import Path

import torch

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from cpdyn import config  # noqa: E402
from cpdyn.dynamics.motion import build_model as build_motion_model  # noqa: E402
from cpdyn.dynamics.motion import frame_features  # noqa: E402
from cpdyn.dynamics.paper_lstm import FeatureLSTM  # noqa: E402
from cpdyn.frames import load_videos  # noqa: E402
from cpdyn.stream import StreamingPredictor, load_predictor  # noqa: E402
from cpdyn.weights import build_model  # noqa: E402


def push_rate(predictor: StreamingPredictor, frames: list[dict]) -> float:
    """Frames per second of ``predictor.push`` over ``frames`` (after 10 frames of warm-up)."""
    predictor.reset()
    for x in frames[:10]:
        predictor.push(x)
    predictor.reset()
    start = time.perf_counter()
    for x in frames:
        predictor.push(x)
    return len(frames) / (time.perf_counter() - start)


def compact_predictor(chosen: StreamingPredictor, modality: str) -> StreamingPredictor:
    """A compact CNN of random weights with LSTMs and step 4's other models of its features' size, the run's
    other settings."""
    torch.manual_seed(0)
    abl = config.load("ablation", REPO / "params.yaml")  # the run's head, depth input and pooling
    tasks = {t: n.tasks[t] for t, n in chosen.extractors.items()}
    net = build_model("compact", modality, tasks, "none", abl.head, 0, abl.depth_input, abl.pool).eval()
    side = config.load("segment", REPO / "params.yaml").input_px
    maps = net.features(torch.zeros(1, net.in_channels, side, side))
    lstms = {t: FeatureLSTM(maps.shape[-2] * maps.shape[-1]).eval() for t in tasks}
    in_features = frame_features(maps).shape[1]
    motion = {  # step 4's other models, as many and as wide as the run's
        kind: {t: build_motion_model(kind, in_features, tasks[t], m.hidden).eval() for t, m in by_task.items()}
        for kind, by_task in chosen.motion_models.items()
    }
    params = REPO / "params.yaml"
    return StreamingPredictor(
        {t: net for t in tasks},
        lstms,
        decision=config.load("continuous", params),
        precision=chosen.precision,
        segment=config.load("segment", params),
        steady_memory=True,
        motion_models=motion,
    )


def stream_command(args: list[str]) -> tuple[float, float, str]:
    """``cpdyn stream`` with ``args``: (start-up s, frames per second) from its last line, and that line."""
    out = subprocess.run(
        [sys.executable, "-m", "cpdyn.cli", "stream", str(REPO / "data/captures"), "--summary-only", *args],
        capture_output=True,
        text=True,
        cwd=REPO,
        check=True,
    ).stdout.strip()
    last = out.splitlines()[-1]
    m = re.search(r"([\d.]+) fps after a start-up of ([\d.]+) s", last)
    return float(m[2]), float(m[1]), last


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=400)
    args = ap.parse_args()
    torch.set_num_threads(1)  # as cpdyn stream: the networks on one core, the frames' decoding on the other
    chosen = load_predictor(REPO / "build", REPO / "params.yaml", steady_memory=True)
    net = next(iter(chosen.extractors.values()))
    data = load_videos(
        REPO / "build/import/videos.csv",
        REPO / "build/segment",
        net.modality,
        depth_input=net.depth_input,
        split_csv=REPO / "build/ablation/fold1/split.csv",
    )
    decoded = [x for v in data.videos.video_id for x in data.inputs[v].decode("cpu")]
    frames = [{net.modality: x[None]} for x in decoded][: args.frames]
    compact = compact_predictor(chosen, net.modality)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, {chosen.precision}\n")
    print("| extractor | predictor alone, frames/s |\n| --- | --- |")
    print(f"| the run's: {net.backbone} on {net.modality} | {push_rate(chosen, frames):.0f} |")
    print(f"| compact CNN on {net.modality} (random weights, models of its size) | {push_rate(compact, frames):.0f} |")
    videos = sorted(data.videos.video_id)
    print("\n| `cpdyn stream`, raw sample | start-up s | frames/s |\n| --- | --- | --- |")
    start, fps, _ = stream_command(["--video", videos[0]])
    print(f"| one video ({videos[0]}) | {start:.1f} | {fps:.0f} |")
    start, fps, _ = stream_command([])
    print(f"| the whole sample | {start:.1f} | {fps:.0f} |")


if __name__ == "__main__":
    main()
