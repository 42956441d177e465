"""One trained cell of step 3 (``RunSpec``): what it is and its name, which names its checkpoint and its rows
in ``test_predictions.csv``. Steps 4 and 5 read an extractor's spec back from its saved state; this module
needs nothing of step 3's training, so they import it alone."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class RunSpec:
    """One cell of the ablation grid: a backbone, a modality, the tasks one network learns, a fold."""

    backbone: str
    modality: str
    tasks: tuple[str, ...]
    # the params of ablation: that make the cell (no defaults: params.yaml's values, ``grid.ablation_grid``)
    weights: str
    head: str
    depth_input: str  # paper (depth / full scale) | garment (relative to the garment's median depth)
    frame_stride: int  # every k-th training and validation frame of each drop
    pool: str  # backbone (torchvision's 6 x 6 / 7 x 7) or a side for AlexNet's and VGG16's pooling
    seed: int  # the training seed: the initial weights, the order of the batches and the augmentation
    # where it runs: the grid's fold and sample, a learning curve's drops
    fold: int = 1
    train_drops: int = 0  # training drops per garment: 0 = all (a learning curve uses fewer)
    test_stride: int = 1  # every k-th test frame (the grid's sample); the extractor's test uses every frame

    @property
    def name(self) -> str:
        extra = (
            (f"-drops{self.train_drops}" if self.train_drops else "")
            + (f"-stride{self.frame_stride}" if self.frame_stride > 1 else "")
            + (f"-test{self.test_stride}" if self.test_stride > 1 else "")
            + f"-seed{self.seed}"
        )
        return f"{self.backbone}-{self.modality}-{'+'.join(self.tasks)}-fold{self.fold}{extra}"
