"""Does weight change the fall? The paired-towel check of the capture generator.

    python benchmarks/bench_fall.py [--drops 4] [--fps 60] [--lift 0] [--no-air]

towel_1 twice, identical but for its areal density (120 and 480 g/m^2: 48 and 194 g), same seed,
each simulated through ``cpdyn synth --catalogue``. Prints, per drop and as medians, the time from
the release to 50, 75 and 90 % of the drop height, and the light/heavy ratios (target: the light
towel's median time to half the drop height at least 10 % longer). ``--lift 0.95`` lifts both
towels by 95 cm instead of the protocol's 42-58 cm, so that they hang clear of the floor.
``--no-air`` switches the air's drag and lift off (vacuum): what remains of the difference comes
from the cloth's own dynamics (the same stiffness carries four times the mass).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from cpdyn.capture_import.drop_truth import half_drop_time  # noqa: E402
from cpdyn.synth.cloth import AirModel  # noqa: E402
from cpdyn.synth.garments import DEFAULT_CATALOGUE  # noqa: E402
from cpdyn.synth.generate import SynthConfig, generate  # noqa: E402
from cpdyn.synth.simulate import DropConfig  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--drops", type=int, default=4)
    ap.add_argument("--fps", type=float, default=60.0)
    ap.add_argument("--seconds", type=float, default=4.5, help="length of each drop")
    ap.add_argument("--lift", type=float, default=0.0, help="lift height in metres (0: the protocol's 42-58 cm)")
    ap.add_argument("--no-air", action="store_true", help="no drag and no lift (vacuum)")
    args = ap.parse_args()
    towel = DEFAULT_CATALOGUE[12]
    air = AirModel(drag_coefficient=0.0, lift_coefficient=0.0, friction_coefficient=0.0) if args.no_air else AirModel()
    drop = DropConfig(lift_height_m=(args.lift, args.lift), air=air) if args.lift else DropConfig(air=air)
    result = {}
    with tempfile.TemporaryDirectory() as tmp:
        for gsm in (120, 480):
            spec = dataclasses.replace(towel, areal_density_gsm=float(gsm))
            cfg = SynthConfig(
                seed=5,
                catalogue=(spec,),
                drops=args.drops,
                frames=int(args.seconds * args.fps),
                fps=args.fps,
                width=64,
                height=48,
                drop=drop,
            )
            t = time.perf_counter()
            out = generate(cfg, Path(tmp) / str(gsm), progress=False)
            rows = []
            for k in range(1, args.drops + 1):
                frames = pd.read_csv(out / "towel_1" / f"move{k}" / "frames.csv")
                if not (frames["phase"] == "fall").any():
                    raise SystemExit(f"drop {k} of the {gsm} g/m^2 towel holds no release: raise --seconds")
                rows.append([half_drop_time(frames, f) for f in (0.5, 0.75, 0.9)])
            result[gsm] = np.array(rows)
            print(
                f"{gsm} g/m^2 ({spec.grams():.0f} g): {time.perf_counter() - t:.0f} s; per drop, s to 50/75/90 % of "
                "the drop:"
            )
            for k, r in enumerate(rows, 1):
                print(f"  move{k}: " + "  ".join(f"{v:.3f}" for v in r))
    light, heavy = np.median(result[120], 0), np.median(result[480], 0)
    lift = f"lift {args.lift:.2f} m" if args.lift else "lift 0.42-0.58 m (the protocol)"
    lift += ", no air" if args.no_air else ""
    print(f"towel_1, {lift}, {args.drops} drops at {args.fps:g} Hz; medians, s to 50 / 75 / 90 % of the drop height:")
    print(f"  light 120 g/m^2: {light[0]:.3f} / {light[1]:.3f} / {light[2]:.3f}")
    print(f"  heavy 480 g/m^2: {heavy[0]:.3f} / {heavy[1]:.3f} / {heavy[2]:.3f}")
    ratio = light / heavy
    print(
        f"  light/heavy:     {ratio[0]:.2f} / {ratio[1]:.2f} / {ratio[2]:.2f}   (target at 50 %: >= 1.10, "
        f"{'met' if ratio[0] >= 1.10 else 'missed'})"
    )


if __name__ == "__main__":
    main()
