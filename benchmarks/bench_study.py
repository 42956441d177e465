"""Throughput of the study's model stages, measured side by side in one run.

    python benchmarks/bench_study.py [--size 128] [--pipeline]

1. Backbone training frames/s, fp32 against bf16 autocast, for every backbone on depth (and
   RGB), with the default profile's head and batch size (params.yaml ablation:).
2. LSTM training windows/s on the sample's training videos: the original per-window scheme
   (4 backbone passes per window, batch 1, torch's LSTM, one step per window) against cached
   feature maps trained in batches with cpdyn's window LSTM kernel, each in fp32 and bf16; the
   cached figure is given per epoch and with computing the cache once amortised over the
   profile's LSTM epochs. Ratios against the fp32 per-window scheme (the original code's
   precision) and against the per-window scheme in the same precision. Then the LSTM layer
   alone (forward and backward of a batch of windows): torch's nn.LSTM, cpdyn's window kernel
   with torch's eager elementwise kernels, and with the fused C cell (the default on a CPU).
3. With --pipeline: the whole ``dvc repro --force`` of the default profile in a temporary copy
   of the repository, with the time of each stage.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch
import yaml

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from cpdyn import config  # noqa: E402
from cpdyn.dynamics import feature_cache as fc  # noqa: E402
from cpdyn.dynamics import train as dy  # noqa: E402
from cpdyn.dynamics.paper_lstm import window_index  # noqa: E402
from cpdyn.frames import VideoSet, load_videos  # noqa: E402
from cpdyn.training import autocast  # noqa: E402
from cpdyn.weights import build_model  # noqa: E402

TASKS = {"shape": 5, "weight": 3}


def train_fps(backbone: str, modality: str, size: int, head: str, batch: int, precision: str, steps: int = 3) -> float:
    net = build_model(
        backbone, modality, TASKS, head=head, weights="none", seed=0, depth_input="paper", pool="backbone"
    ).to(memory_format=torch.channels_last)
    opt = torch.optim.Adam([p for p in net.parameters() if p.requires_grad], lr=1e-4)
    x = torch.rand(batch, 1 if modality == "depth" else 3, size, size).contiguous(memory_format=torch.channels_last)
    y = {t: torch.randint(0, n, (batch,)) for t, n in TASKS.items()}
    times = []
    for _ in range(steps + 1):
        t0 = time.perf_counter()
        with autocast(precision):
            out = net(x)
        loss = sum(torch.nn.functional.cross_entropy(out[t].float(), y[t]) for t in TASKS)
        opt.zero_grad()
        loss.backward()
        opt.step()
        times.append(time.perf_counter() - t0)
    return batch / min(times[1:])


def lstm_windows_per_s(
    params: dict, segment_dir: str | Path, n_videos: int, batch_sizes: list[int], epochs: int = 3
) -> None:
    """Per-window recompute (the original) against cached feature maps, on the sample's training videos.

    Both schemes are warmed up first (oneDNN builds its kernels on first use); the cached scheme
    is then timed over ``epochs`` epochs, the per-window one over ``n_videos`` videos' windows."""
    lp = params["lstm"]
    base = config.build("lstm", lp)  # params.yaml's recipe; the timings below change epochs, batch and precision
    data = load_videos(
        REPO / "build/import/videos.csv",
        segment_dir,
        "depth",
        depth_input="paper",
        fold=1,
        val_garments=params["ablation"]["val_garments"],
    )
    train = data.subset("train")
    original = fc.freeze(
        build_model(
            "alexnet",
            "depth",
            TASKS,
            head=params["ablation"]["head"],
            weights="none",
            seed=0,
            depth_input="paper",
            pool="backbone",
        ),
        fold_head=False,
    )  # as the original code
    net = fc.freeze(copy.deepcopy(original))  # cpdyn's: the frozen Linear-only head folded
    windows = window_index({v: len(train.inputs[v]) for v in train.videos.video_id}, lp["window"])
    side = next(iter(train.inputs.values())).shape[-1]
    fmap = fc.feature_maps(net, next(iter(train.inputs.values()))[:1], "fp32").shape[1:]
    print(
        f"\nLSTM training, {side}x{side} input (feature maps {'x'.join(map(str, fmap))}), {len(windows)} windows of "
        f"{lp['window']} frames "
        f"from {len(train.videos)} training videos, alexnet depth, head {params['ablation']['head']}:"
    )
    empty = VideoSet(train.videos.iloc[:0], {})

    def videos(rows):
        rows = rows.reset_index(drop=True)
        return VideoSet(rows, {v: train.inputs[v] for v in rows.video_id})

    warm, few = videos(train.videos.iloc[:1]), videos(train.videos.iloc[1 : 1 + n_videos])
    n_few = len(window_index({v: len(few.inputs[v]) for v in few.videos.video_id}, lp["window"]))
    baseline = {}
    for precision in ("fp32", "bf16"):
        cfg = dataclasses.replace(base, epochs=1, batch_size=1, scheme="per_window", precision=precision, seed=0)
        dy.train_lstm(original, "shape", warm, empty, cfg, progress=False)
        t0 = time.perf_counter()
        dy.train_lstm(original, "shape", few, empty, cfg, progress=False)
        baseline[precision] = n_few / (time.perf_counter() - t0)
    print(
        f"  per-window recompute (the original: 4 backbone passes, batch 1, torch's LSTM, a step per window; {n_few} "
        "windows timed): "
        f"fp32 {baseline['fp32']:.1f} windows/s, bf16 {baseline['bf16']:.1f} windows/s"
    )
    for precision in ("fp32", "bf16"):
        fc.cache_features(net, warm, precision, progress=False)
        t0 = time.perf_counter()
        cache = fc.cache_features(net, train, precision, progress=False)
        cache_s = time.perf_counter() - t0
        print(f"  {precision}: feature cache of {sum(len(x) for x in train.inputs.values())} frames {cache_s:.2f} s")
        for batch in batch_sizes:
            cfg = dataclasses.replace(base, epochs=1, batch_size=batch, precision=precision, seed=0)
            dy.train_lstm(net, "shape", train, empty, cfg, progress=False, train_cache=cache, val_cache={})
            cfg = dataclasses.replace(base, epochs=epochs, batch_size=batch, precision=precision, seed=0)
            t0 = time.perf_counter()
            dy.train_lstm(net, "shape", train, empty, cfg, progress=False, train_cache=cache, val_cache={})
            epoch_s = (time.perf_counter() - t0) / epochs
            per_epoch = len(windows) / epoch_s
            amortised = len(windows) * lp["epochs"] / (cache_s + lp["epochs"] * epoch_s)
            print(
                f"    cached, batch {batch:3d}: {per_epoch:7.0f} windows/s per epoch "
                f"({per_epoch / baseline['fp32']:4.0f}x fp32 per-window, "
                f"{per_epoch / baseline[precision]:4.0f}x {precision} per-window); {amortised:6.0f} with the cache "
                "amortised over "
                f"{lp['epochs']} epochs ({amortised / baseline['fp32']:4.0f}x, {amortised / baseline[precision]:4.0f}x)"
            )
    lstm_kernel_ms(fmap[-1], fmap[0], lp["batch_size"])


def lstm_kernel_ms(map_side: int, channels: int, batch: int, repeats: int = 10) -> None:
    """Forward + backward of one FeatureLSTM batch per kernel and precision, the same windows for all."""
    from cpdyn.dynamics.paper_lstm import FeatureLSTM

    torch.manual_seed(0)
    lstm = FeatureLSTM(map_side * map_side)
    # the layout of windows cut from the channels_last feature cache
    windows = torch.randn(batch, 3, map_side, map_side, channels).permute(0, 1, 4, 2, 3)
    row = []
    for precision in ("fp32", "bf16"):
        for kernel in ("torch", "window", "fused"):
            times = []
            for _ in range(repeats + 1):
                t0 = time.perf_counter()
                with autocast(precision):
                    out = lstm(windows, kernel=kernel)
                out.float().square().sum().backward()
                times.append(time.perf_counter() - t0)
            row.append(f"{precision} {kernel} {1e3 * min(times[1:]):.1f}")
    print(
        f"  LSTM layer alone, batch {batch} ({batch * channels} sequences of {map_side * map_side} features), forward "
        "+ backward, ms: " + ", ".join(row)
    )


def pipeline(tmp: Path) -> None:
    work = tmp / "repo"
    subprocess.run(["git", "clone", "-q", str(REPO), str(work)], check=True)
    shutil.copytree(REPO / "data", work / "data")
    for path in ("dvc.yaml", "params.yaml", "notebooks", "cpdyn"):  # the working tree, committed or not
        src = REPO / path
        shutil.rmtree(work / path, ignore_errors=True) if src.is_dir() else None
        (shutil.copytree(src, work / path) if src.is_dir() else shutil.copy(src, work / path))
    stages = [s for s in yaml.safe_load((work / "dvc.yaml").read_text())["stages"]]
    total = 0.0
    print("\nFull pipeline (dvc repro --force, default profile), per stage:")
    for stage in stages:
        t0 = time.perf_counter()
        env = {
            **os.environ,
            "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}",
        }  # papermill, jupyter
        run = subprocess.run(
            [sys.executable, "-m", "dvc", "repro", "--force", "--single-item", stage],
            cwd=work,
            capture_output=True,
            text=True,
            env=env,
        )
        dt = time.perf_counter() - t0
        total += dt
        if run.returncode != 0:
            print(run.stdout[-2000:], run.stderr[-2000:])
            raise SystemExit(f"stage {stage} failed")
        print(f"  {stage:12s} {dt:7.1f} s")
    print(f"  {'total':12s} {total:7.1f} s ({total / 60:.1f} min)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--pipeline", action="store_true", help="also time a full dvc repro --force in a temporary copy")
    ap.add_argument("--pipeline-only", action="store_true", help="only the pipeline timing")
    ap.add_argument(
        "--per-window-videos", type=int, default=4, help="training videos timed for the (slow) per-window scheme"
    )
    ap.add_argument("--lstm-only", action="store_true", help="only the LSTM figures")
    args = ap.parse_args()
    torch.set_num_threads(max(1, torch.get_num_threads()))
    params = yaml.safe_load((REPO / "params.yaml").read_text())
    if args.pipeline_only:
        with tempfile.TemporaryDirectory() as tmp:
            pipeline(Path(tmp))
        return
    ab = params["ablation"]
    size = params["segment"]["input_px"]
    if not args.lstm_only:
        print(
            f"Backbone training throughput ({size}x{size}, head {ab['head']}, batch {ab['batch_size']}, shape+weight "
            "heads, Adam), "
            f"{torch.get_num_threads()} threads:"
        )
    for backbone in () if args.lstm_only else ("alexnet", "vgg16", "resnet18"):
        for modality in ("depth", "rgb"):
            fp32 = train_fps(backbone, modality, size, ab["head"], ab["batch_size"], "fp32")
            bf16 = train_fps(backbone, modality, size, ab["head"], ab["batch_size"], "bf16")
            print(
                f"  {backbone:9s} {modality:5s} fp32 {fp32:7.1f} frames/s   bf16 {bf16:7.1f} frames/s   bf16/fp32 "
                f"{bf16 / fp32:4.2f}x"
            )
    batches = sorted({params["lstm"]["batch_size"], 128})
    lstm_windows_per_s(params, REPO / "build/segment", args.per_window_videos, batches)
    if size != 256:  # the paper's input size: segment the sample at 256 x 256 into a temporary folder
        import pandas as pd

        from cpdyn.config import SegmentConfig
        from cpdyn.segmentation.run import segment_manifest

        with tempfile.TemporaryDirectory() as tmp:
            seg = {k: v for k, v in params["segment"].items() if k in SegmentConfig.__dataclass_fields__}
            segment_manifest(
                pd.read_csv(REPO / "build/import/manifest.csv"),
                tmp,
                SegmentConfig(**{**seg, "input_px": 256}),
                progress=False,
            )
            lstm_windows_per_s(params, tmp, 1, batches)
    if args.pipeline:
        with tempfile.TemporaryDirectory() as tmp:
            pipeline(Path(tmp))


if __name__ == "__main__":
    main()
