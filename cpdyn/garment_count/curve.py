"""The garment-count curve: fixed test and validation garments, the training garments of each point (k garments
of each shape, a seeded subset per run), and the trend of accuracy against k fitted with its uncertainty.

A point of the curve is a run: k, its training garments and its seed. The runs at one k differ in both, so
their spread holds the training noise and the choice of garments. The trend is accuracy = a + b ln k, fitted by
least squares; its interval comes from resampling the runs within each k (a bootstrap), and so does the k at
which the trend reaches a target accuracy."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cpdyn.errors import ParamError
from cpdyn.metrics import bootstrap_ci
from cpdyn.params_schema import check_fields, param


@dataclass(frozen=True)
class CurveConfig:
    """The garment-count curve (``curve:``): its fixed garments, its points, its recipe's choices and its trend."""

    test_per_shape: int = param(minimum=1, doc="test garments of each shape, never trained on")
    val_per_shape: int = param(minimum=1, doc="validation garments of each shape (the best epoch)")
    split_seed: int = param(minimum=0, doc="draws the test and validation garments")
    ks: str = param(doc="training garments of each shape at each point of the curve, comma-separated")
    seeds: str = param(doc="the training seeds of each point, comma-separated: one garment subset each")
    subset_seed: int = param(minimum=0, doc="draws each run's training garments")
    extractor: str = param(doc="the extractor's cell, backbone-modality (the default pipeline's selected one)")
    dynamics: str = param(doc="the model of the features over time (a dynamics registry entry: sequence, the GRU)")
    target: float = param(minimum=0, maximum=1, doc="the accuracy the trend is asked about")
    k_max: float = param(minimum=1, doc="garments a shape beyond which the trend is not extrapolated")
    n_boot: int = param(minimum=100, doc="bootstrap resamples of the intervals and of the trend")

    def __post_init__(self):
        check_fields(self, "curve")
        for name in ("ks", "seeds"):
            values = self.numbers(name)
            if not values or len(set(values)) != len(values) or min(values) < (1 if name == "ks" else 0):
                raise ParamError(f"curve.{name} {getattr(self, name)!r}: distinct whole numbers, comma-separated")
        if len(self.numbers("ks")) < 2:
            raise ParamError(f"curve.ks {self.ks!r}: a trend needs two values of k at least")

    def numbers(self, name: str) -> list[int]:
        """``ks`` or ``seeds`` as numbers (an ill-formed list is an empty one)."""
        try:
            return [int(v) for v in str(getattr(self, name)).split(",") if v.strip()]
        except ValueError:
            return []


@dataclass(frozen=True)
class StudySplit:
    """Per shape the garment numbers held out for testing, for validation, and those left to train on."""

    test: dict[str, tuple[int, ...]]
    val: dict[str, tuple[int, ...]]
    pool: dict[str, tuple[int, ...]]

    def role(self, shape: str, number: int) -> str:
        """``test``, ``val`` or ``pool``: where garment ``number`` of ``shape`` stands at every point of the curve."""
        return "test" if number in self.test[shape] else "val" if number in self.val[shape] else "pool"


def study_split(numbers: dict[str, list[int]], test_per_shape: int, val_per_shape: int, seed: int) -> StudySplit:
    """Per shape (``numbers``: its garment numbers), ``test_per_shape`` test and ``val_per_shape`` validation
    garments drawn with ``seed``, fixed for every point of the curve; the rest is the training pool."""
    rng = np.random.default_rng(seed)
    test, val, pool = {}, {}, {}
    for shape in sorted(numbers):
        own = sorted(numbers[shape])
        if len(own) < test_per_shape + val_per_shape + 1:
            raise ValueError(
                f"{shape} has {len(own)} garments: the study needs {test_per_shape} test, {val_per_shape} "
                "validation and at least one training garment of each shape"
            )
        drawn = [own[i] for i in rng.permutation(len(own))]
        test[shape] = tuple(sorted(drawn[:test_per_shape]))
        val[shape] = tuple(sorted(drawn[test_per_shape : test_per_shape + val_per_shape]))
        pool[shape] = tuple(sorted(drawn[test_per_shape + val_per_shape :]))
    return StudySplit(test, val, pool)


@dataclass(frozen=True)
class CurveRun:
    """One point of the curve: ``k`` training garments of each shape (``train``), trained with ``seed``."""

    k: int
    seed: int
    train: dict[str, tuple[int, ...]]


def curve_runs(split: StudySplit, ks: list[int], seeds: list[int], subset_seed: int) -> list[CurveRun]:
    """For each k of ``ks``, one run per seed, each on its own seeded subset of k training garments of each shape
    (drawn from the pool with ``subset_seed`` and the run's seed, so that a run's garments are fixed by its
    params); a k larger than some shape's pool is a ``ValueError``."""
    smallest = min(len(p) for p in split.pool.values())
    if any(k < 1 or k > smallest for k in ks):
        raise ValueError(f"k {ks}: each from 1 to {smallest} (the smallest training pool of a shape)")
    runs = []
    for k in ks:
        for seed in seeds:
            rng = np.random.default_rng([subset_seed, k, seed])
            train = {
                s: tuple(sorted(int(g) for g in rng.choice(p, size=k, replace=False))) for s, p in split.pool.items()
            }
            runs.append(CurveRun(k, seed, train))
    return runs


def fit_log_trend(k, accuracy, *, target: float, n_boot: int, seed: int, k_max: float, garments=None) -> dict:
    """accuracy = a + b ln k over the runs (``k``: one value a run), by least squares, with 95 % intervals from
    ``n_boot`` resamples of the runs within each k; and the k at which the trend reaches ``target``
    (``k_target``), with its interval. ``accuracy`` is one value a run, or [runs, test sequences] (1/0, or a share,
    per sequence) with ``garments`` (each sequence's garment): a resample then also draws the test garments with
    replacement (the same ones for every run), so the interval holds the test garments' sampling as well as the
    runs'. Where the trend does not reach the target by ``k_max`` in more than 2.5 % of the resamples (a flat or
    falling trend, or one too shallow), the upper bound is None: the data cannot tell how many garments it would
    take."""
    k = np.asarray(k, float)
    per_sequence = np.asarray(accuracy, float)
    if per_sequence.ndim == 1:
        per_sequence, garments = per_sequence[:, None], None
    elif garments is None or len(garments) != per_sequence.shape[1]:
        raise ValueError("per-sequence accuracies need each sequence's garment (garments)")
    levels = np.unique(k)
    if len(levels) < 2:
        raise ValueError("a trend needs runs at two values of k at least")

    def fit(kk, yy):
        b, a = np.polyfit(np.log(kk), yy, 1)
        return a, b

    def crossing(a, b):
        power = (target - a) / b if b > 0 else np.inf
        return float(np.exp(power)) if power < 700 else np.inf

    y = per_sequence.mean(1)
    a, b = fit(k, y)
    rng = np.random.default_rng(seed)
    groups = [np.flatnonzero(k == lv) for lv in levels]
    if garments is not None:
        _, which = np.unique(np.asarray(garments), return_inverse=True)
        sums = np.stack([np.bincount(which, weights=row) for row in per_sequence])  # [runs, garments]
        counts = np.bincount(which).astype(float)
    draws = np.empty((n_boot, 2))
    for i in range(n_boot):
        idx = np.concatenate([rng.choice(g, size=len(g), replace=True) for g in groups])
        if garments is None:
            yy = y[idx]
        else:
            drawn = rng.integers(0, len(counts), size=len(counts))
            yy = sums[idx][:, drawn].sum(1) / counts[drawn].sum()
        draws[i] = fit(k[idx], yy)
    crossings = np.array([crossing(*d) for d in draws])  # inf where a resample's trend never reaches the target
    lo = float(np.quantile(crossings, 0.025, method="lower"))
    hi = float(np.quantile(crossings, 0.975, method="higher"))
    point = crossing(a, b)
    grid = np.geomspace(1, 4 * levels.max(), 25)  # the fitted trend and its 95 % band, to k = 4 x the largest run's
    curves = draws[:, :1] + draws[:, 1:] * np.log(grid)

    def r(v) -> float:
        return round(float(v), 4)

    return {
        "model": "accuracy = a + b ln k",
        "a": r(a),
        "b": r(b),
        "a_ci95": [r(v) for v in np.percentile(draws[:, 0], [2.5, 97.5])],
        "b_ci95": [r(v) for v in np.percentile(draws[:, 1], [2.5, 97.5])],
        "target": target,
        "k_target": r(point) if point <= k_max else None,
        "k_target_ci95": [r(lo) if lo <= k_max else None, r(hi) if hi <= k_max else None],
        "told": bool(hi <= k_max),
        "k_max": k_max,
        "runs": int(len(k)),
        "resamples_garments": garments is not None,
        "band": {
            "k": [round(float(v), 4) for v in grid],
            "fit": [r(v) for v in a + b * np.log(grid)],
            "lo": [r(v) for v in np.percentile(curves, 2.5, axis=0)],
            "hi": [r(v) for v in np.percentile(curves, 97.5, axis=0)],
        },
    }


def point_summary(k, per_sequence, garments, *, n_boot: int, seed: int) -> list[dict]:
    """Per value of k: the runs' mean accuracy, their standard deviation (the seeds and garment subsets), and a
    95 % interval over the test garments of the runs' averaged per-sequence accuracy (a cluster bootstrap), with
    the number of runs."""
    k = np.asarray(k)
    per_sequence = np.asarray(per_sequence, float)
    out = []
    for level in np.unique(k):
        rows = per_sequence[k == level]
        acc = rows.mean(1)
        lo, hi = bootstrap_ci(rows.mean(0), n_boot, seed=seed, clusters=garments)
        out.append(
            {
                "k": int(level),
                "runs": int(len(rows)),
                "mean": round(float(acc.mean()), 4),
                "sd": round(float(acc.std(ddof=1)), 4) if len(rows) > 1 else None,
                "ci95": [round(lo, 4), round(hi, 4)],
                "by_run": [round(float(v), 4) for v in acc],
            }
        )
    return out
