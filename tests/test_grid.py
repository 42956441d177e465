"""Step 3's grid on equal terms: depth and RGB cells of one architecture, each backbone at its own rate, every
k-th frame of the unseen garments tested, garment-level intervals, and the extractor step 4 receives is the
grid's best cell on the validation garments."""

import numpy as np
import pytest
import torch
from torch import nn

from cpdyn import config, models, weights
from cpdyn.ablation.grid import cell_train_config, plan, validation_score
from cpdyn.ablation.outputs import save_selected
from cpdyn.ablation.train import train_cells
from cpdyn.dynamics.feature_cache import load_extractors
from cpdyn.errors import ParamError
from cpdyn.frames import TASK_CLASSES, garment_numbers, video_split
from cpdyn.metrics import class_average_ci
from cpdyn.models import backbone_names
from cpdyn.params_schema import parse_backbone_lr
from tests.conftest import REPO
from tests.test_retrain import segmented_videos

TASKS = {"shape": 5, "weight": 3}


def _layers(net: nn.Module) -> list[tuple[str, str]]:
    return [(name, repr(m)) for name, m in net.named_modules() if not list(m.children())]


@pytest.mark.parametrize("backbone", ["compact", "alexnet", "vgg16", "resnet18"])
def test_a_backbones_depth_and_rgb_cells_differ_only_in_the_first_convolutions_input(backbone):
    depth = weights.build_model(backbone, "depth", TASKS, "none", "1024,256", 0, "garment", "3")
    rgb = weights.build_model(backbone, "rgb", TASKS, "none", "1024,256", 0, "garment", "3")
    d_layers, r_layers = _layers(depth), _layers(rgb)
    assert len(d_layers) == len(r_layers)
    differ = [(d, r) for d, r in zip(d_layers, r_layers, strict=True) if d != r]
    assert len(differ) == 1  # one layer, the first convolution, and only in its input channels
    (d_name, d_repr), (r_name, r_repr) = differ[0]
    assert d_name == r_name and d_repr.replace("Conv2d(1,", "Conv2d(3,", 1) == r_repr
    assert rgb.first_conv().in_channels == 3 and depth.first_conv().in_channels == 1
    shapes = lambda net: {k: tuple(v.shape) for k, v in net.state_dict().items()}
    d_shapes, r_shapes = shapes(depth), shapes(rgb)
    assert d_shapes.keys() == r_shapes.keys()
    assert [k for k in d_shapes if d_shapes[k] != r_shapes[k]] == [f"features.{d_name.split('.', 1)[1]}.weight"]
    x = torch.rand(2, 3, 64, 64)
    assert {t: v.shape for t, v in rgb(x).items()} == {t: v.shape for t, v in depth(x[:, :1]).items()}


def test_with_pretrained_weights_rgb_keeps_torchvisions_stem_that_its_weights_fit(tmp_path):
    state = {k: torch.zeros_like(v) for k, v in models._torchvision_model("alexnet").state_dict().items()}
    path = tmp_path / "alexnet.pth"
    torch.save(state, path)
    assert models.stem_for(str(path)) == "torchvision" and models.stem_for("none") == "shared"
    rgb = weights.build_model("alexnet", "rgb", TASKS, str(path), "1024,256", 0, "garment", "3")
    conv = rgb.first_conv()
    assert (conv.in_channels, conv.kernel_size, conv.stride) == (3, (11, 11), (4, 4))  # torchvision's AlexNet stem
    assert torch.equal(conv.weight, state["features.0.weight"])  # and the file's weights in it
    depth = weights.build_model("alexnet", "depth", TASKS, str(path), "1024,256", 0, "garment", "3")
    assert (depth.first_conv().in_channels, depth.first_conv().kernel_size) == (1, (7, 7))  # the new depth conv


def test_each_backbone_trains_at_its_own_rate_and_a_bad_rate_is_named():
    assert parse_backbone_lr("alexnet:0.0003, vgg16:1e-4", backbone_names()) == {
        "alexnet": 0.0003,
        "vgg16": 0.0001,
    }
    assert parse_backbone_lr("", backbone_names()) == {}
    for bad in ("alexnet:fast", "resnet:0.001", "alexnet:0", "alexnet:1e-3,alexnet:1e-4"):
        with pytest.raises(ParamError, match="ablation.backbone_lr"):
            parse_backbone_lr(bad, backbone_names())
    train = plan(config.load("ablation", REPO / "params.yaml"), None).train
    assert cell_train_config(train, "alexnet", {"alexnet": 1e-4}).lr == 1e-4
    assert cell_train_config(train, "compact", {"alexnet": 1e-4}) == train
    with pytest.raises(ParamError, match="ablation.backbone_lr"):
        plan(config.load("ablation", REPO / "params.yaml", {"backbone_lr": "alexnet:x"}), None)  # before any stage


def test_the_class_average_interval_resamples_garments():
    # two classes, two garments each: garment g3 (class 1) is always wrong, the others always right
    actual = np.array([0] * 4 + [0] * 4 + [1] * 4 + [1] * 4)
    predicted = np.array([0] * 4 + [0] * 4 + [1] * 4 + [0] * 4)
    garments = np.repeat(["g1", "g2", "g3", "g4"], 4)
    lo, hi = class_average_ci(actual, predicted, garments, 2, 2000, seed=0)
    assert lo < 0.75 < hi and hi == 1.0  # the point (1 + 0.5) / 2 inside; a draw without g4 reaches 1 ...
    assert lo == 0.5  # ... and one with g3 alone of class 1 falls to (1 + 0) / 2
    assert class_average_ci(actual, predicted, garments, 2, 2000, seed=0) == (lo, hi)  # seeded
    right = class_average_ci(actual, actual, garments, 2, 500, seed=0)
    assert right == (1.0, 1.0)
    # resampling frames one by one would be far narrower: the interval is the garments'
    frames_lo, frames_hi = class_average_ci(actual, predicted, np.arange(len(actual)), 2, 2000, seed=0)
    assert frames_hi - frames_lo < hi - lo


def test_the_grid_tests_every_kth_frame_and_step_4_receives_its_best_cell_on_the_validation_garments(tmp_path):
    videos_csv, segment_dir = segmented_videos(tmp_path, frames=9)
    overrides = {"backbones": "compact", "extractors": "all", "modalities": "depth,rgb", "folds": "1"}
    overrides |= {"grid_frame_stride": 2, "grid_epochs": 2, "frame_stride": 2, "epochs": 2, "grid_test_stride": 3}
    overrides |= {"learning_curve": "", "head": "16", "batch_size": 4, "backbone_lr": "compact:0.01", "seeds": 2}
    cfg = config.load("ablation", REPO / "params.yaml", overrides)

    def train():
        return train_cells(
            cfg,
            plan(cfg, garment_numbers(videos_csv)),
            videos_csv=videos_csv,
            segment_dir=segment_dir,
            checkpoint_dir=tmp_path / "checkpoints",
            progress=False,
            device="cpu",
        )

    grid, extractor, selected, _, candidates = train()
    assert {(r.spec.backbone, r.spec.modality) for r in grid} == {("compact", "depth"), ("compact", "rgb")}
    tests = set(video_split(videos_csv, 1, cfg.val_garments).query("split == 'test'").video_id)
    for r in grid:
        assert set(r.predictions.video_id) == tests  # every unseen garment's drop ...
        for _, frames in r.predictions[r.predictions.task == "shape"].groupby("video_id"):
            assert frames.frame_index.tolist() == [0, 3, 6]  # ... on every 3rd of its 9 frames
        assert r.train_flops > 0 and r.seconds > 0
        assert r.history.shape[0] == 2  # grid_epochs
    assert sorted((r.spec.modality, r.spec.seed) for r in grid) == [(m, s) for m in ("depth", "rgb") for s in (42, 43)]
    mean_ce = {
        m: np.mean([-validation_score(r.history, r.spec.tasks) for r in grid if r.spec.modality == m])
        for m in ("depth", "rgb")
    }  # the extractor: the lowest validation cross-entropy, mean over the seeds
    assert selected == ("compact", min(mean_ce, key=mean_ce.get)) and candidates == grid
    best = next(r for r in grid if (r.spec.backbone, r.spec.modality) == selected and r.spec.seed == 42)
    # the grid's terms are the extractor's: fold 1's extractor is the grid's cell itself (each seed), tested on
    # every frame; step 4 reads the first seed's
    assert sorted(r.spec.seed for r in extractor) == [42, 43]
    first = next(r for r in extractor if r.spec.seed == 42)
    for name, value in best.net.state_dict().items():
        assert torch.equal(first.net.state_dict()[name], value), name
    for _, frames in first.predictions[first.predictions.task == "shape"].groupby("video_id"):
        assert frames.frame_index.tolist() == list(range(9))
    assert train()[2] == selected  # read back from the finished checkpoints: the same choice
    out = tmp_path / "ablation"
    out.mkdir()
    save_selected(out, [first], *selected, 1, plan(cfg, None).train, {})
    (net, state), *_ = load_extractors(out).values()  # what step 4 reads
    assert (state["spec"]["backbone"], state["spec"]["modality"]) == selected
    for name, value in best.net.state_dict().items():
        assert torch.equal(net.state_dict()[name], value), name
    assert all(len(TASK_CLASSES[t]) == n for t, n in net.tasks.items())
