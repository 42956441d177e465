"""Throughput of the capture path: generator, import and segmentation frames/s.

    python benchmarks/bench_capture_path.py [--frames 40]

Generator: one full-resolution drop (640x480, 30 Hz) on one worker, then one drop per core
in parallel. Import: the bundled sample (data/captures). Segmentation: HSV + morphology +
components on 640x480 frames from the generator run, on one core (cv2.setNumThreads(1)).
"""

from __future__ import annotations

import argparse
import glob
import os
import sys
import tempfile
import time
from pathlib import Path

import cv2

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from cpdyn import config  # noqa: E402
from cpdyn.capture_import import import_captures  # noqa: E402
from cpdyn.config import SegmentConfig  # noqa: E402
from cpdyn.segmentation.masks import segment_frame  # noqa: E402
from cpdyn.synth.generate import SynthConfig, generate  # noqa: E402
from cpdyn.synth.simulate import DropConfig  # noqa: E402


def _import_config(source: Path):
    """params.yaml's import: section, reading ``source``."""
    return config.load("import", REPO / "params.yaml", {"source": str(source)})


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--frames", type=int, default=40, help="frames per simulated drop")
    args = ap.parse_args()
    cores = os.cpu_count() or 1
    with tempfile.TemporaryDirectory() as tmp:
        rates = {}
        for contact in (False, True):  # the cloth through itself (before), and with layer contact (the default)
            drop = DropConfig(layer_contact=contact)
            one = SynthConfig(seed=0, shapes=("shirt",), garments_per_shape=1, drops=1, frames=args.frames, drop=drop)
            t = time.perf_counter()
            generate(one, Path(tmp) / f"one{contact}", workers=1, progress=False)
            gen1 = args.frames / (time.perf_counter() - t)
            par = SynthConfig(
                seed=0, shapes=("shirt",), garments_per_shape=1, drops=cores, frames=args.frames, drop=drop
            )
            t = time.perf_counter()
            generate(par, Path(tmp) / ("par" if contact else "par_through"), workers=cores, progress=False)
            rates[contact] = (gen1, cores * args.frames / (time.perf_counter() - t))
        for contact, (gen1, genp) in rates.items():
            label = "layer contact" if contact else "no layer contact"
            print(f"generator 640x480 @30 Hz, shirt, {label:16s}, 1 worker:  {gen1:7.1f} frames/s")
            print(
                f"generator 640x480 @30 Hz, shirt, {label:16s}, {cores} workers: {genp:7.1f} frames/s  "
                f"({genp / gen1:.2f}x; target >= 10)"
            )

        frames = [
            cv2.imread(f) for f in sorted(glob.glob(str(Path(tmp) / "par" / "shirt_1" / "move*" / "rgb" / "*.jpg")))
        ]
        cv2.setNumThreads(1)
        p = SegmentConfig()
        segment_frame(frames[0], p)
        n, t = 0, time.perf_counter()
        while time.perf_counter() - t < 3.0:
            for f in frames:
                segment_frame(f, p)
            n += len(frames)
        seg = n / (time.perf_counter() - t)
        print(f"segmentation 640x480, 1 core (HSV+morph+blobs): {seg:7.1f} frames/s  (target >= 1000)")
        cv2.setNumThreads(0)

        sample = REPO / "data" / "captures"
        if sample.exists():
            t = time.perf_counter()
            res = import_captures(_import_config(sample), Path(tmp) / "imp", progress=False)
            dt = time.perf_counter() - t
            print(
                f"import (bundled sample, {res.summary['frames']} RGB-D pairs at {res.summary['resolution']}, {cores} "
                f"workers): {res.summary['frames'] / dt:7.1f} frames/s"
            )
            big = Path(tmp) / "par"
            t = time.perf_counter()
            res = import_captures(_import_config(big), Path(tmp) / "imp2", progress=False)
            dt = time.perf_counter() - t
            print(
                f"import (640x480 captures, {res.summary['frames']} RGB-D pairs, {cores} workers): "
                f"{res.summary['frames'] / dt:7.1f} frames/s"
            )
        else:
            print("import: data/captures missing (run make setup); skipped")


if __name__ == "__main__":
    main()
