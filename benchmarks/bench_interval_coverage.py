"""How often the grid's 95 % intervals hold the cell's true class average, on simulated cells whose truth is known.

    python benchmarks/bench_interval_coverage.py [--reps 1000] [--boot 2000]

A grid cell's interval (Tables 1 and 2) is a two-level percentile bootstrap over the unseen garments of fold 1 and
the training seeds (``cpdyn.metrics``: ``SeedGarmentDraws``, ``seed_garment_replicates``, ``percentile_interval``,
the code step 3 runs). On fold 1 that is one garment of each of the 5 shapes. A percentile bootstrap over so few
garments is known to be too narrow: it resamples the 5 garments it has, so its spread is that of the mean over
them, less a fifth of it, and it has no tail for what 5 garments cannot show. This script measures how often it
holds the truth. Each simulated cell has, per shape, a population of garments whose accuracies vary around the
shape's (on the logit scale, sd ``garment_sd``), a training-seed shift of the whole cell (sd ``seed_sd``), a
seed-by-garment term (sd ``seed_sd``), and binomial test frames (100 a garment, fold 1's every 4th frame of 10
drops); its truth is the class average expected over garments and seeds, computed once from 200,000 draws. It
prints, per setting, the share of simulated runs whose 95 % interval holds the truth, with 3 seeds and 1 or 4
garments of each shape (fold 1 alone, the four folds pooled); then, for two cells of the same truth on the same
garments, how often their paired interval (step 3's "A beats B") excludes zero. Beside each, the same with a
candidate fix, ``cpdyn.metrics.small_sample_interval`` (the interval widened to about a t interval over the
garments).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
SHAPE_MEANS = (0.08, 0.22, 0.73, 0.60, 0.10)  # per-shape accuracy of the size of the compact depth cell's
FRAMES = 100  # test frames of a garment on fold 1 (10 drops x 40 frames, every 4th)


def logit(p):
    return np.log(p) - np.log1p(-p)


def sigmoid(x):
    return 1 / (1 + np.exp(-x))


def simulate_counts(
    rng, means, garments: int, seeds: int, garment_sd: float, seed_sd: float, frames: int, garment_z=None
):
    """One simulated cell: confusion counts ``[S, G, K, K]`` for ``garments`` garments of each of the K shapes
    (garment i of shape k is garment ``k * garments + i``), every wrong frame counted as the next shape.
    ``garment_z``: the garments' standard normal draws ``[K, garments]`` (None: drawn here), so that two cells can
    see garments alike (a garment hard for one is hard for the other)."""
    k = len(means)
    z = rng.standard_normal((k, garments)) if garment_z is None else garment_z
    base = logit(np.asarray(means))[:, None] + garment_sd * z  # [K, Gk]
    shift = seed_sd * rng.standard_normal((seeds, 1, 1)) + seed_sd * rng.standard_normal((seeds, k, garments))
    right = rng.binomial(frames, sigmoid(base[None] + shift))  # [S, K, Gk]
    counts = np.zeros((seeds, k * garments, k, k), dtype=np.int64)
    for shape in range(k):
        for i in range(garments):
            g = shape * garments + i
            counts[:, g, shape, shape] = right[:, shape, i]
            counts[:, g, shape, (shape + 1) % k] = frames - right[:, shape, i]
    return counts


def truth(rng, means, garment_sd: float, seed_sd: float, draws: int = 200_000) -> float:
    """The class average a cell's interval estimates: per shape the accuracy expected over garments and seeds (the
    frames' binomial noise averages out), then their mean."""
    z = rng.standard_normal((draws, 3))
    x = logit(np.asarray(means))[:, None] + garment_sd * z[None, :, 0] + seed_sd * (z[None, :, 1] + z[None, :, 2])
    return float(sigmoid(x).mean(1).mean())


def observed(counts) -> float:
    """The class average of ``counts`` on its own garments, mean over the seeds: the interval's estimate, as step 3
    takes a cell's (``GridCell.by_seed``'s mean)."""
    from cpdyn.metrics import class_average

    return float(class_average(counts.sum(1)).mean())


def coverage(rng, reps: int, boot: int, garments: int, seeds: int, garment_sd: float, seed_sd: float) -> dict:
    """The share of ``reps`` simulated cells whose 95 % interval (the grid's code) holds the truth, and the mean
    width of the interval, in points; ``corrected``: the same with ``cpdyn.metrics.small_sample_interval``."""
    from cpdyn.metrics import SeedGarmentDraws, percentile_interval, seed_garment_replicates, small_sample_interval

    true = truth(rng, SHAPE_MEANS, garment_sd, seed_sd)
    held, fixed, widths = 0, 0, []
    for rep in range(reps):
        counts = simulate_counts(rng, SHAPE_MEANS, garments, seeds, garment_sd, seed_sd, FRAMES)
        draws = SeedGarmentDraws.draw(seeds, counts.shape[1], boot, seed=rep)
        lo, hi = percentile_interval(seed_garment_replicates(counts, draws))
        held += lo <= true <= hi
        widths.append(hi - lo)
        low, high = small_sample_interval((lo, hi), observed(counts), counts.shape[1])
        fixed += low <= true <= high
    return {"coverage": held / reps, "corrected": fixed / reps, "width": 100 * float(np.mean(widths))}


def false_claims(rng, reps: int, boot: int, garments: int, seeds: int, garment_sd: float, seed_sd: float, rho: float):
    """Two cells of the same truth (the same shape accuracies), on the same garments, whose garment effects
    correlate by ``rho``: the shares of ``reps`` simulated pairs whose paired 95 % interval of the difference (step
    3's: both cells read with the same draws) excludes zero, which the report would state as "A beats B" (nominal
    5 %): with the percentile interval, and with ``cpdyn.metrics.small_sample_interval``."""
    from cpdyn.metrics import SeedGarmentDraws, percentile_interval, seed_garment_replicates, small_sample_interval

    k, said, fixed = len(SHAPE_MEANS), 0, 0
    for rep in range(reps):
        z = rng.standard_normal((k, garments))
        other = rho * z + np.sqrt(1 - rho**2) * rng.standard_normal((k, garments))
        a, b = (
            simulate_counts(rng, SHAPE_MEANS, garments, seeds, garment_sd, seed_sd, FRAMES, garment_z=g)
            for g in (z, other)
        )
        draws = SeedGarmentDraws.draw(seeds, a.shape[1], boot, seed=rep)
        lo, hi = percentile_interval(seed_garment_replicates(a, draws) - seed_garment_replicates(b, draws))
        said += lo > 0 or hi < 0
        low, high = small_sample_interval((lo, hi), observed(a) - observed(b), a.shape[1])
        fixed += low > 0 or high < 0
    return said / reps, fixed / reps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--reps", type=int, default=1000, help="simulated cells (or pairs) per row")
    parser.add_argument(
        "--boot", type=int, default=2000, help="bootstrap resamples per interval (the grid's ablation.n_boot)"
    )
    args = parser.parse_args()
    sys.path.insert(0, str(REPO))
    rng = np.random.default_rng(2026)
    print(
        f"{args.reps} simulated cells per row, 3 seeds, {FRAMES} test frames a garment, shape accuracies "
        f"{', '.join(f'{100 * m:.0f}' for m in SHAPE_MEANS)} %; the share whose 95 % interval holds the truth:"
    )
    print(
        "| garment sd (logit) | seed sd (logit) | garments of each shape | coverage | mean width (points) "
        "| coverage, small-sample correction |"
    )
    print("| --- | --- | --- | --- | --- | --- |")
    for garment_sd in (0.5, 1.0, 1.25, 1.5, 2.0):
        for seed_sd in (0.1, 0.3):
            for garments in (1, 4):
                c = coverage(rng, args.reps, args.boot, garments, 3, garment_sd, seed_sd)
                print(
                    f"| {garment_sd} | {seed_sd} | {garments} | {100 * c['coverage']:.0f} % | {c['width']:.1f} "
                    f"| {100 * c['corrected']:.0f} % |"
                )
    print()
    print(
        "Two cells of the same truth on the same garments (garment effects correlated by rho; garment sd 1.25, seed "
        "sd 0.3): the share of pairs whose paired 95 % interval excludes zero, a claim that one beats the other "
        "(nominal 5 %):"
    )
    print("| rho | garments of each shape | false claims | false claims, small-sample correction |")
    print("| --- | --- | --- | --- |")
    for rho in (0.0, 0.5, 0.8):
        for garments in (1, 4):
            rate, fixed = false_claims(rng, args.reps, args.boot, garments, 3, 1.25, 0.3, rho)
            print(f"| {rho} | {garments} | {100 * rate:.1f} % | {100 * fixed:.1f} % |")


if __name__ == "__main__":
    main()
