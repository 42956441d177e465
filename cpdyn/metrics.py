"""Accuracy bookkeeping shared by every stage: confusion counts, per-class accuracy rows, bootstrap
intervals, and how the reports print them."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class ConfusionCounts:
    """A confusion matrix of counts: rows are actual classes, columns predicted ones."""

    classes: tuple[str, ...]
    counts: np.ndarray = field(default=None)

    def __post_init__(self):
        if self.counts is None:
            self.counts = np.zeros((len(self.classes), len(self.classes)), dtype=np.int64)

    def add(self, actual, predicted) -> ConfusionCounts:
        """Count pairs given as class indices or class names (scalars or sequences)."""
        a, p = np.atleast_1d(actual), np.atleast_1d(predicted)
        if a.shape != p.shape:
            raise ValueError(f"actual and predicted differ in length: {a.shape} vs {p.shape}")
        index = lambda v: np.array([self.classes.index(x) if isinstance(x, str) else int(x) for x in v], dtype=np.int64)
        np.add.at(self.counts, (index(a), index(p)), 1)
        return self

    def row_normalised(self) -> np.ndarray:
        totals = self.counts.sum(axis=1, keepdims=True)
        return np.divide(self.counts, totals, out=np.zeros(self.counts.shape, float), where=totals > 0)

    def per_class_accuracy(self) -> dict[str, float]:
        """Recall of each class (the paper's per-class accuracy); NaN for a class never seen."""
        totals = self.counts.sum(axis=1)
        return {
            c: (float(self.counts[i, i] / totals[i]) if totals[i] else float("nan")) for i, c in enumerate(self.classes)
        }

    def accuracy(self) -> float:
        total = self.counts.sum()
        return float(np.trace(self.counts) / total) if total else float("nan")


def accuracy_row(cm: ConfusionCounts) -> list[float]:
    """Per-class accuracy in % and their average (the paper's Average column)."""
    per = [100 * v for v in cm.per_class_accuracy().values()]
    return per + [float(np.nanmean(per))]


def bootstrap_ci(
    correct: np.ndarray, n_boot: int, level: float = 0.95, *, seed: int, clusters=None
) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean over sequences.

    ``correct``: 0/1 per sequence, or any per-sequence value. ``clusters``: a label per sequence (its
    garment): the bootstrap then resamples whole clusters, with replacement, and takes the mean over the
    sequences of the clusters drawn (a cluster bootstrap: the drops of one garment are not independent, so
    resampling them one by one would make the interval look tighter than the evidence is)."""
    correct = np.asarray(correct, dtype=float)
    if len(correct) == 0:
        return float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    if clusters is None:
        means = correct[rng.integers(0, len(correct), size=(n_boot, len(correct)))].mean(1)
    else:
        _, which = np.unique(np.asarray(clusters), return_inverse=True)
        sums, counts = np.bincount(which, weights=correct), np.bincount(which).astype(float)
        drawn = rng.integers(0, len(sums), size=(n_boot, len(sums)))
        means = sums[drawn].sum(1) / counts[drawn].sum(1)
    lo, hi = np.quantile(means, [(1 - level) / 2, 1 - (1 - level) / 2])
    return float(lo), float(hi)


def class_average_ci(
    actual: np.ndarray, predicted: np.ndarray, clusters, n_classes: int, n_boot: int, *, seed: int, level: float = 0.95
) -> tuple[float, float]:
    """Percentile bootstrap interval of the class-average accuracy (the mean recall over the classes present)
    of frames with class indices ``actual`` and ``predicted``, resampling whole ``clusters`` (each frame's
    garment) with replacement: a garment's frames are not independent, so the interval is the garments'."""
    actual, predicted = np.asarray(actual, dtype=np.int64), np.asarray(predicted, dtype=np.int64)
    if len(actual) == 0:
        return float("nan"), float("nan")
    _, which = np.unique(np.asarray(clusters), return_inverse=True)
    counts = np.zeros((which.max() + 1, n_classes, n_classes))
    np.add.at(counts, (which, actual, predicted), 1)  # one confusion matrix per garment
    drawn = np.random.default_rng(seed).integers(0, len(counts), size=(n_boot, len(counts)))
    pooled = counts[drawn].sum(1)  # [n_boot, K, K]
    totals = pooled.sum(2)
    recall = np.divide(np.einsum("bkk->bk", pooled), totals, out=np.full(totals.shape, np.nan), where=totals > 0)
    lo, hi = np.quantile(np.nanmean(recall, 1), [(1 - level) / 2, 1 - (1 - level) / 2])
    return float(lo), float(hi)


def pct(value: float) -> str:
    """A share as a percentage with one decimal: 0.4033 -> ``40.3``."""
    return f"{100 * value:.1f}"


def small_sample_interval(bounds, estimate: float, clusters: int) -> tuple[float, float]:
    """A percentile bootstrap interval over ``clusters`` = n garments widened about its ``estimate`` by
    t(n - 1) / z * sqrt(n / (n - 1)), about a t interval: the bootstrap puts the variance of a mean over n clusters
    at (n - 1) / n of what it is, and its normal tail is too light for a small n (1.58 times as wide for 5 garments,
    1.10 for 20). In simulation it brings the share of "A beats B" between equal cells from 14-18 % to 2-4 % on 5
    garments (benchmarks/bench_interval_coverage.py); the study's intervals are still the plain percentile ones."""
    from scipy import stats

    lo, hi = bounds
    c = stats.t.ppf(0.975, clusters - 1) / stats.norm.ppf(0.975) * np.sqrt(clusters / (clusters - 1))
    return float(estimate - (estimate - lo) * c), float(estimate + (hi - estimate) * c)


def ci(bounds) -> str:
    """A 95 % interval of shares as whole percentages: (0.28, 0.54) -> ``[28, 54]``."""
    return f"[{100 * bounds[0]:.0f}, {100 * bounds[1]:.0f}]"


def confusion_from_predictions(pred, task: str) -> ConfusionCounts:
    """The confusion counts of ``task`` over prediction rows (``task``, ``actual``, ``predicted``)."""
    from cpdyn.labels import TASK_CLASSES

    sub = pred[pred["task"] == task]
    return ConfusionCounts(TASK_CLASSES[task]).add(sub["actual"].tolist(), sub["predicted"].tolist())


def garment_confusions(actual, predicted, clusters, garments, n_classes: int) -> np.ndarray:
    """One confusion matrix of counts per garment of ``garments`` (in that order, so that the runs of several
    training seeds line up), ``[G, K, K]``, from frames with class indices ``actual`` and ``predicted`` and each
    frame's garment ``clusters``."""
    index = {g: i for i, g in enumerate(garments)}
    which = np.array([index[g] for g in clusters], dtype=np.int64)
    counts = np.zeros((len(garments), n_classes, n_classes))
    np.add.at(counts, (which, np.asarray(actual, dtype=np.int64), np.asarray(predicted, dtype=np.int64)), 1)
    return counts


def class_average(counts: np.ndarray) -> np.ndarray:
    """The class-average accuracy (mean recall over the classes present) of confusion counts ``[..., K, K]``."""
    totals = counts.sum(-1)
    hits = np.diagonal(counts, axis1=-2, axis2=-1)
    recall = np.divide(hits, totals, out=np.full(totals.shape, np.nan), where=totals > 0)
    with np.errstate(all="ignore"):
        return np.nanmean(recall, -1)


@dataclass(frozen=True)
class SeedGarmentDraws:
    """The resamples of a two-level bootstrap: per resample, training seeds and garments drawn with replacement.
    Two cells read with the same draws are compared on the same garments and matched seeds (a paired test)."""

    seeds: np.ndarray  # [n_boot, S] indices of the seeds drawn
    garments: np.ndarray  # [n_boot, G] indices of the garments drawn

    @classmethod
    def draw(cls, n_seeds: int, n_garments: int, n_boot: int, *, seed: int) -> SeedGarmentDraws:
        rng = np.random.default_rng(seed)
        return cls(rng.integers(0, n_seeds, (n_boot, n_seeds)), rng.integers(0, n_garments, (n_boot, n_garments)))


def seed_garment_replicates(counts: np.ndarray, draws: SeedGarmentDraws) -> np.ndarray:
    """Per resample of ``draws``, the mean over the seeds drawn of each seed's class-average accuracy on the
    garments drawn: ``counts`` ``[S, G, K, K]`` (one confusion matrix per training seed and garment) -> ``[n_boot]``.
    Its spread covers both what another set of garments and what another training run would give."""
    picked = counts[draws.seeds[:, :, None], draws.garments[:, None, :]]  # [n_boot, S, G, K, K]
    return class_average(picked.sum(2)).mean(1)


def percentile_interval(values: np.ndarray, level: float = 0.95) -> tuple[float, float]:
    lo, hi = np.quantile(np.asarray(values, dtype=float), [(1 - level) / 2, 1 - (1 - level) / 2])
    return float(lo), float(hi)
