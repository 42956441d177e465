"""Continuous-perception decisions over a video (step 5's core, used by later stages).

The original study slides a 3-frame window one frame at a time and gets class
probabilities (softmax) for every window. At step i the moving average is
``MA_i = mean(p_1 .. p_i)``; the sequence's score per class is the mean of
``MA_1 .. MA_N`` and the decision is the class with the highest score.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


def moving_average(probs: np.ndarray) -> np.ndarray:
    """``MA[i] = mean(probs[0..i])`` for window probabilities ``probs`` of shape [N, C]."""
    probs = np.asarray(probs, dtype=np.float64)
    if probs.ndim != 2 or len(probs) == 0:
        raise ValueError(f"expected window probabilities of shape [N, C] with N >= 1, got {probs.shape}")
    return np.cumsum(probs, axis=0) / np.arange(1, len(probs) + 1)[:, None]


def sequence_scores(probs: np.ndarray) -> np.ndarray:
    """The per-class score of a sequence: the mean of its moving averages MA_1..MA_N."""
    return moving_average(probs).mean(axis=0)


def sequence_decision(probs: np.ndarray) -> int:
    return int(np.argmax(sequence_scores(probs)))


@dataclass
class ConfusionCounts:
    """A confusion matrix of counts: rows are actual classes, columns predicted ones."""

    classes: tuple[str, ...]
    counts: np.ndarray = field(default=None)

    def __post_init__(self):
        if self.counts is None:
            self.counts = np.zeros((len(self.classes), len(self.classes)), dtype=np.int64)

    def add(self, actual, predicted) -> "ConfusionCounts":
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
        return {c: (float(self.counts[i, i] / totals[i]) if totals[i] else float("nan")) for i, c in enumerate(self.classes)}

    def accuracy(self) -> float:
        total = self.counts.sum()
        return float(np.trace(self.counts) / total) if total else float("nan")
