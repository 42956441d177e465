"""The study's captures: its catalogue drawn (``catalogue.draw_catalogue``) and every garment's drops simulated
with the generator (``cpdyn synth``'s ``generate``) at the bundled sample's camera, size and rate, into one
capture folder that step 1 imports unchanged (``catalogue.csv`` with the drawn garments among its files).

    python -m cpdyn.garment_count.captures studies/garment_count/params.yaml --out studies/garment_count/build/captures
"""

from __future__ import annotations

import argparse
from pathlib import Path

from cpdyn import config
from cpdyn.errors import run_command
from cpdyn.garment_count.catalogue import CatalogueConfig, draw_catalogue
from cpdyn.garment_count.params import load


def synth_config(cfg: CatalogueConfig, thresholds: tuple[float, float]):
    """The generator's config of the study: the drawn catalogue (weight classes by ``thresholds``, grams), the
    study's drops and frames, the sample's PNG compression."""
    from cpdyn.synth.generate import SynthConfig

    return SynthConfig(
        seed=cfg.synth_seed,
        catalogue=tuple(draw_catalogue(cfg.per_shape, cfg.catalogue_seed, thresholds)),
        drops=cfg.drops,
        frames=cfg.frames,
        fps=cfg.fps,
        width=cfg.width,
        height=cfg.height,
        png_compression=9,
        weight_thresholds_g=thresholds,
    )


def main(argv=None) -> int:
    from cpdyn.synth.generate import command_line, generate

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("params", help="the study's params file")
    ap.add_argument("--out", required=True, help="the capture folder to write")
    ap.add_argument("--workers", type=int, default=None, help="processes (default: every core)")
    ap.add_argument("--quiet", action="store_true")
    args = ap.parse_args(argv)

    def run():
        weights = config.load("import", args.params)  # the weight classes' thresholds, as step 1 reads them
        cfg = synth_config(load(args.params, "catalogue", CatalogueConfig), (weights.light_max_g, weights.heavy_min_g))
        out = generate(cfg, Path(args.out), workers=args.workers, progress=not args.quiet, command=command_line())
        print(f"wrote {cfg.drops * len(cfg.garments())} drops of {cfg.frames} frames to {out}")
        return 0

    return run_command("garment-count captures", run)


if __name__ == "__main__":
    raise SystemExit(main())
