"""Leave-one-garment-out splits (the paper's protocol, used by the model stages).

Fold ``k`` holds out garment ``k`` of every shape as the unseen test set. Validation holds out whole
training garments too: ``val_garments`` garments of every shape, the ones numbered after ``k`` (wrapping
round: fold 4 of garments 1-4 validates on garment 1), so that the best epoch and every recipe choice are
made on garments the network never trained on, and never on a fold's test garments. The rest train.
"""

from __future__ import annotations

import pandas as pd

from cpdyn.errors import ParamError


def garment_number(garment: str) -> int:
    return int(str(garment).rsplit("_", 1)[1])


def garment_kind(garment: str) -> str:
    """``pant_2`` -> ``pant``: the shape a garment's name numbers it within."""
    return str(garment).rsplit("_", 1)[0]


def shape_garment_numbers(videos: pd.DataFrame) -> dict[str, set[int]]:
    """Per shape (the garments' name prefix), the garment numbers of ``videos`` (column ``garment``)."""
    garments = pd.Series(sorted(set(videos["garment"])), dtype=object)
    return {kind: set(g.map(garment_number)) for kind, g in garments.groupby(garments.map(garment_kind))}


def validation_numbers(numbers: list[int], fold: int, val_garments: int) -> list[int]:
    """Of one shape's garment numbers, the ``val_garments`` that validate on ``fold``: those after ``fold``,
    wrapping round."""
    rest = sorted(n for n in set(numbers) if n != fold)
    return ([n for n in rest if n > fold] + [n for n in rest if n < fold])[:val_garments]


def leave_one_garment_out(videos: pd.DataFrame, *, fold: int, val_garments: int) -> pd.Series:
    """``split`` per row of ``videos`` (columns ``video_id``, ``garment``): train, val or test."""
    numbers = videos["garment"].map(garment_number)
    if fold not in set(numbers):
        raise ParamError(
            f"fold {fold}: no garment number {fold} in the videos (garments are numbered {sorted(set(numbers))})"
        )
    split = pd.Series("train", index=videos.index, name="split")
    split[numbers == fold] = "test"
    kinds = videos["garment"].map(garment_kind)
    for kind, group in videos.groupby(kinds, sort=True):
        own = group["garment"].map(garment_number)
        train_left = len(set(own) - {fold}) - val_garments
        if train_left < 1:
            raise ParamError(
                f"fold {fold}: {kind} has {len(set(own) - {fold})} garment(s) besides its test garment, so "
                f"ablation.val_garments {val_garments} leaves none to train on: lower ablation.val_garments in "
                "params.yaml (0 validates on nothing and keeps the last epoch)"
            )
        val = validation_numbers(list(own), fold, val_garments)
        split[group.index[own.isin(val)]] = "val"
    return split
