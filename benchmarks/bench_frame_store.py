"""Step 3's frames at the paper's input size: memory, load and data time per epoch against the number of frames,
for the frame store (each batch's frames read from step 2's files and decoded to float32) and for the float32 copy it
replaced (every video scaled to float32 once, concatenated, then made channels-last for training).

    python benchmarks/bench_frame_store.py [--side 256] [--frames 2000,4000,8000] [--modality rgb]
        [--stage [--baseline path/to/a/worktree/of/earlier/code] [--stage-frames 4000,8000]]

It writes synthetic segmented videos as step 2 writes them (``np.savez``: uint8 RGB, 16-bit depth, the mask;
200 frames a drop, a garment square on a zero background) into ``--work``, then measures each way at each size in
a fresh process: the seconds of one load (``frames.load_videos``, or the float copy), the seconds to make every
training batch of one epoch (64 frames, the seeded order of ``training.epoch_batches``; no model), the peak
resident memory (VmHWM) and the peak anonymous memory (RssAnon, sampled:
what a process holds of its own, which processes do not share). The last lines extrapolate linearly in frames
to the paper's 40000 (20 garments x 10 drops x 200 frames) in one process and under torchrun with 4 processes:
file pages a process maps (a ``--baseline`` that maps the files) are the page cache's, shared by the processes;
anonymous memory is each process's.
Training time is the model's (FLOPs: docs/benchmarks.md), not the data's. With ``--stage`` it then runs step 3
itself (``ablation.run.run_stage``: a one-epoch compact grid on fold 1, one seed, ``STAGE_OVERRIDES``) on each size,
with this checkout's code and with ``--baseline``'s, and prints the stage's seconds, its peak resident memory and
its peak anonymous memory (the resident memory less any clean pages of files it maps, which the kernel can
drop and read again), then steps 4-5's frame path on the extractor it trained (``features_child``): the load, the
feature cache's seconds and bytes a frame, and the same two peaks.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pandas as pd

REPO = Path(__file__).resolve().parents[1]
FRAMES_PER_DROP = 200
PAPER_FRAMES = 40000


def write_data_set(work: Path, side: int, frames: int) -> None:
    """``frames`` frames in drops of 200, one drop a garment (5 shapes), as step 2 writes them, and videos.csv."""
    seg = work / "segment"
    seg.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(0)
    rows = []
    shapes = ("pant", "shirt", "sweater", "towel", "tshirt")
    for i in range(-(-frames // FRAMES_PER_DROP)):
        shape, number = shapes[i % 5], i // 5 + 1
        vid = f"{shape}_{number}_move1"
        rows.append({"video_id": vid, "garment": f"{shape}_{number}", "shape": shape, "weight_class": "light"})
        path = seg / f"{vid}.npz"
        if path.exists():
            continue
        mask = np.zeros((FRAMES_PER_DROP, side, side), np.uint8)
        mask[:, side // 4 : 3 * side // 4, side // 4 : 3 * side // 4] = 1
        depth = (rng.integers(900, 1400, (FRAMES_PER_DROP, side, side)) * mask).astype(np.uint16)
        rgb = (rng.integers(0, 256, (FRAMES_PER_DROP, side, side, 3)) * mask[..., None]).astype(np.uint8)
        np.savez(path, depth=depth, rgb=rgb, mask=mask, frame=np.arange(1, FRAMES_PER_DROP + 1, dtype=np.int32))
    pd.DataFrame(rows).to_csv(work / f"videos-{frames}.csv", index=False)
    pd.DataFrame(rows).assign(split="train").to_csv(work / f"split-{frames}.csv", index=False)  # every frame trains


class PeakAnonymous:
    """The largest RssAnon of this process, sampled every 10 ms while the context runs."""

    def __enter__(self):
        self.peak, self._stop = 0, threading.Event()
        self._thread = threading.Thread(target=self._sample, daemon=True)
        self._thread.start()
        return self

    def _sample(self):
        while not self._stop.is_set():
            self.peak = max(self.peak, status_kb("RssAnon"))
            time.sleep(0.01)

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()
        self.peak = max(self.peak, status_kb("RssAnon"))


def status_kb(key: str) -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(key + ":"):
            return int(line.split()[1])
    return 0


def child(way: str, work: Path, frames: int, modality: str) -> dict:
    """One way at one size, in this (fresh) process."""
    import torch

    from cpdyn import stage_files as files
    from cpdyn.frames import load_videos, model_input, video_input, video_split
    from cpdyn.segmented import load_segmented
    from cpdyn.training import epoch_batches

    torch.set_num_threads(1)
    videos_csv, split_csv = work / f"videos-{frames}.csv", work / f"split-{frames}.csv"
    base_anon = status_kb("RssAnon")
    with PeakAnonymous() as anon:
        start = time.perf_counter()
        if way == "store":
            data = load_videos(videos_csv, work / "segment", modality, depth_input="garment", split_csv=split_csv)
        else:  # the float copy: every video scaled to float32 as it is loaded
            videos = video_split(videos_csv, split_csv=split_csv)
            inputs = {
                v: video_input(load_segmented(files.segmented_video(work / "segment", v)), modality, 16, "garment")
                for v in videos["video_id"]
            }
        load_s = time.perf_counter() - start
        start = time.perf_counter()
        if way == "store":
            x, _, _ = data.frames(("shape",))
        else:  # concatenated, then channels-last, as training held it
            x = torch.cat(list(inputs.values())).contiguous(memory_format=torch.channels_last)
        checksum = 0.0
        for idx in epoch_batches(len(x), 64, 42, 1):
            xb = model_input(x[idx], "cpu") if way == "store" else x[idx]
            checksum += float(xb[:, :, 0, 0].sum())
        epoch_s = time.perf_counter() - start
    return {
        "way": way,
        "frames": frames,
        "load_s": round(load_s, 2),
        "epoch_data_s": round(epoch_s, 2),
        "peak_rss_gb": round(status_kb("VmHWM") / 1e6, 2),
        "peak_anon_gb": round((anon.peak - base_anon) / 1e6, 2),
        "checksum": checksum,
    }


STAGE_OVERRIDES = {  # the measurement's step 3: a one-epoch compact grid on fold 1, one seed
    "backbones": "compact",
    "extractors": "compact",
    "grid_epochs": 1,
    "epochs": 1,
    "folds": "1",
    "seeds": 1,
    "learning_curve": "",
    "val_garments": 1,
}


def stage_child(work: Path, frames: int, modality: str, tree: Path) -> dict:
    """Step 3's ``run_stage`` on the data set, as the code of ``tree`` (a checkout) runs it, in this process."""
    sys.path.insert(0, str(tree))
    import torch

    from cpdyn import config
    from cpdyn.ablation.run import AblationPaths, run_stage

    torch.set_num_threads(1)
    cfg = config.load("ablation", tree / "params.yaml", {**STAGE_OVERRIDES, "modalities": modality})
    out = work / f"stage-{frames}-{tree.name}"
    shutil.rmtree(out, ignore_errors=True)  # a fresh run: no finished cell to resume
    paths = AblationPaths(
        videos_csv=work / f"videos-{frames}.csv",
        segment_dir=work / "segment",
        checkpoint_dir=out / "checkpoints",
        out_dir=out / "ablation",
        plots_dir=out / "plots",
        metrics_path=out / "ablation.json",
        grid_path=out / "ablation_grid.json",
    )
    start = time.perf_counter()
    with PeakAnonymous() as anon:
        run_stage(cfg, paths, device="cpu", nproc=1, progress=False)
    metrics = json.loads((out / "ablation.json").read_text())
    return {
        "code": tree.name,
        "frames": frames,
        "stage_s": round(time.perf_counter() - start, 1),
        "peak_rss_gb": round(status_kb("VmHWM") / 1e6, 2),
        "peak_anon_gb": round(anon.peak / 1e6, 2),
        "shape_test_acc": metrics.get("shape_test_acc"),
    }


def features_child(work: Path, frames: int) -> dict:
    """Steps 4 and 5's frame path on the data set, in this process: the extractor step 3 trained (``--stage``'s run
    with this code) frozen, every video of its fold loaded (``feature_cache.extractor_videos``) and its feature
    maps cached (``cache_features``): what each of steps 4 and 5 does per fold before any dynamics model."""
    import torch

    from cpdyn.dynamics import feature_cache as fc

    torch.set_num_threads(1)
    fold_dir = work / f"stage-{frames}-{REPO.name}" / "ablation" / "fold1"
    (net, _), *_ = fc.load_extractors(fold_dir).values()
    net = fc.freeze(net)
    with PeakAnonymous() as anon:
        start = time.perf_counter()
        data = fc.extractor_videos(net, work / f"videos-{frames}.csv", work / "segment", fold_dir / "split.csv")
        load_s = time.perf_counter() - start
        start = time.perf_counter()
        cache = fc.cache_features(net, data, "fp32", progress=False)
        cache_s = time.perf_counter() - start
    held = sum(c.numel() * c.element_size() for c in cache.values())
    return {
        "frames": frames,
        "load_s": round(load_s, 2),
        "feature_cache_s": round(cache_s, 1),
        "cache_kb_per_frame": round(held / frames / 1e3, 1),
        "peak_rss_gb": round(status_kb("VmHWM") / 1e6, 2),
        "peak_anon_gb": round(anon.peak / 1e6, 2),
    }


def run_stage_table(args, work: Path, sizes: list[int]) -> None:
    """Step 3 itself with this checkout's code and with ``--baseline``'s (a git worktree of an earlier commit)."""
    trees = [REPO] + ([Path(args.baseline)] if args.baseline else [])
    rows = []
    for n in sizes:
        for tree in trees:
            cmd = [sys.executable, __file__, "--side", str(args.side), "--modality", args.modality, "--work", args.work]
            done = subprocess.run(cmd + ["--stage-child", f"{tree}:{n}"], capture_output=True, text=True)
            if done.returncode:
                sys.exit(done.stderr[-3000:])
            rows.append(json.loads(done.stdout.strip().splitlines()[-1]))
    print(f"\nstep 3 ({args.modality}, {STAGE_OVERRIDES}), one thread:")
    print(pd.DataFrame(rows).to_string(index=False))
    rows = []
    for n in sizes:  # steps 4-5's frame path on the extractor this code's step 3 trained
        cmd = [sys.executable, __file__, "--side", str(args.side), "--work", args.work, "--features-child", str(n)]
        done = subprocess.run(cmd, capture_output=True, text=True)
        if done.returncode:
            sys.exit(done.stderr[-3000:])
        rows.append(json.loads(done.stdout.strip().splitlines()[-1]))
    print("\nsteps 4-5's frame path (fold 1's extractor, every video loaded and its feature maps cached), one thread:")
    print(pd.DataFrame(rows).to_string(index=False))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--side", type=int, default=256)
    ap.add_argument("--frames", default="2000,4000,8000")
    ap.add_argument("--modality", default="rgb", choices=("rgb", "depth"))
    ap.add_argument("--work", default="/tmp/cpdyn-frame-store")
    ap.add_argument("--stage", action="store_true", help="also run step 3 itself on the data set (minutes)")
    ap.add_argument("--baseline", help="with --stage: a checkout of earlier code to run step 3 with too")
    ap.add_argument("--stage-frames", help="with --stage: its sizes (default: --frames)")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    ap.add_argument("--stage-child", help=argparse.SUPPRESS)
    ap.add_argument("--features-child", type=int, help=argparse.SUPPRESS)
    args = ap.parse_args()
    work = Path(args.work) / f"side{args.side}"
    if args.features_child:
        print(json.dumps(features_child(work, args.features_child)))
        return
    if args.stage_child:
        tree, frames = args.stage_child.rsplit(":", 1)
        print(json.dumps(stage_child(work, int(frames), args.modality, Path(tree))))
        return
    if args.child:
        way, frames = args.child.split(":")
        print(json.dumps(child(way, work, int(frames), args.modality)))
        return
    sizes = [int(n) for n in args.frames.split(",")]
    stage_sizes = [int(n) for n in (args.stage_frames or args.frames).split(",")]
    for n in sorted(set(sizes) | (set(stage_sizes) if args.stage else set())):
        write_data_set(work, args.side, n)
    disk = sum(p.stat().st_size for p in (work / "segment").glob("*.npz")) / len(list((work / "segment").glob("*.npz")))
    rows = []
    for n in sizes:
        for way in ("float", "store"):
            cmd = [sys.executable, __file__, "--side", str(args.side), "--modality", args.modality]
            done = subprocess.run(cmd + ["--work", args.work, "--child", f"{way}:{n}"], capture_output=True, text=True)
            if done.returncode:
                sys.exit(done.stderr)
            rows.append(json.loads(done.stdout.strip().splitlines()[-1]))
    table = pd.DataFrame(rows)
    same = table.groupby("frames")["checksum"].nunique().eq(1).all()
    print(f"{args.modality} at {args.side} px, one process, one thread; the same floats both ways: {same}\n")
    print(table.drop(columns="checksum").to_string(index=False))
    print(f"\nstep 2's files: {disk / FRAMES_PER_DROP / 1e3:.0f} kB a frame on disk (uncompressed npz)")
    columns = ["peak_anon_gb", "peak_rss_gb", "load_s"]
    fit = {way: np.polyfit(g["frames"], g[columns], 1) for way, g in table.groupby("way")}
    largest = table[table["frames"] == table["frames"].max()].set_index("way")
    mapped_gb = PAPER_FRAMES * disk / FRAMES_PER_DROP / 1e9
    print(f"\nextrapolated to {PAPER_FRAMES} frames (linear in frames; disk {mapped_gb:.1f} GB of segmented files):")
    for way, (slope, icept) in fit.items():
        # never below what the largest size measured (a fit over noise can fall)
        anon, rss, load = np.maximum(slope * PAPER_FRAMES + icept, largest.loc[way, columns].to_numpy(float))
        shared = min(max(rss - anon, 0.0), mapped_gb) if way == "store" else 0.0  # the mapped pages: page cache
        print(
            f"  {way}: one process {rss:.1f} GB resident ({anon:.1f} GB its own), load {load:.0f} s; "
            f"4 processes {4 * (rss - shared) + shared:.1f} GB (each its own, the mapped pages once)"
        )
    if args.stage:
        run_stage_table(args, work, stage_sizes)


if __name__ == "__main__":
    main()
