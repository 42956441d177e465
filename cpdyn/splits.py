"""Leave-one-garment-out splits (the paper's protocol, used by the model stages).

Fold ``k`` holds out garment ``k`` of every shape as the unseen test set; the videos of
the other garments are split into train and validation (``val_frac`` of each garment's
videos, at least one where a garment has two or more). The paper's split is fold 1.
Splitting by video keeps near-identical consecutive frames out of both train and val.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from cpdyn.errors import ParamError


def garment_number(garment: str) -> int:
    return int(str(garment).rsplit("_", 1)[1])


def leave_one_garment_out(videos: pd.DataFrame, fold: int = 1, val_frac: float = 0.2, seed: int = 0) -> pd.Series:
    """``split`` per row of ``videos`` (columns ``video_id``, ``garment``): train, val or test."""
    numbers = videos["garment"].map(garment_number)
    if fold not in set(numbers):
        raise ParamError(
            f"fold {fold}: no garment number {fold} in the videos (garments are numbered {sorted(set(numbers))})"
        )
    split = pd.Series("train", index=videos.index, name="split")
    split[numbers == fold] = "test"
    rng = np.random.default_rng(seed)
    for _, group in videos[numbers != fold].groupby("garment", sort=True):
        ids = sorted(group["video_id"].unique())
        n_val = max(1, round(val_frac * len(ids))) if len(ids) > 1 and val_frac > 0 else 0
        val_ids = set(rng.permutation(ids)[:n_val])
        split[group.index[group["video_id"].isin(val_ids)]] = "val"
    return split
