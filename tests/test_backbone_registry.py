"""A backbone is one trunk function and one registry entry: a toy backbone added through the registry alone is
trained by step 3 (grid cell and extractor), named in its tables, saved, and loaded back by step 4 as the
network it trained."""

from functools import partial

import pytest
import torch
from torch import nn

from cpdyn import config, models, weights
from cpdyn.ablation.grid import plan
from cpdyn.ablation.outputs import grid_metrics, paper_table, save_selected
from cpdyn.ablation.train import train_cells
from cpdyn.dynamics.feature_cache import load_extractors
from cpdyn.errors import CpdynError
from cpdyn.frames import garment_numbers, video_split
from cpdyn.labels import TASK_CLASSES
from cpdyn.params_schema import parse_list
from tests.conftest import REPO
from tests.test_retrain import segmented_videos


def toy_trunk(tv, modality: str, pool: str, *, width: int):
    """One strided 3x3 convolution and a ReLU, pooled to 2 x 2 (``pool`` is not used)."""
    features = nn.Sequential(nn.Conv2d(1 if modality == "depth" else 3, width, 3, stride=2), nn.ReLU())
    return features, nn.AdaptiveAvgPool2d(2), width * 4


TOY = models.Backbone("toy", "toy CNN", partial(toy_trunk, width=6))


@pytest.fixture
def toy_registered():
    models.register_backbone(TOY)
    yield TOY
    del models.BACKBONES[TOY.name]


def test_a_backbone_unknown_to_the_registry_is_an_error_naming_the_known_ones():
    with pytest.raises(CpdynError, match=r"ablation.backbones: toy not allowed.*alexnet, vgg16, resnet18, compact"):
        parse_list("compact,toy", models.backbone_names(), "ablation.backbones")
    with pytest.raises(CpdynError, match="backbone 'toy' is not one of alexnet"):
        models.GarmentNet("toy", "depth", {"shape": 5}, "16", "garment", "backbone", "shared")
    with pytest.raises(ValueError, match="registered already"):
        models.register_backbone(models.get_backbone("compact"))
    with pytest.raises(ValueError, match="first conv"):
        models.register_backbone(models.Backbone("other", "other", TOY.trunk, torchvision=True))


def test_a_toy_backbone_added_through_the_registry_is_trained_tabled_saved_and_loaded(toy_registered, tmp_path):
    videos_csv, segment_dir = segmented_videos(tmp_path)
    overrides = {"backbones": "toy", "extractors": "toy", "modalities": "depth", "epochs": 1, "folds": "1"}
    overrides |= {"grid_frame_stride": 2, "grid_epochs": 1, "frame_stride": 2, "learning_curve": ""}
    overrides |= {"head": "16", "batch_size": 4, "seeds": 1}
    cfg = config.load("ablation", REPO / "params.yaml", overrides)
    grid_plan = plan(cfg, garment_numbers(videos_csv))
    grid, extractor, selected, _, _ = train_cells(
        cfg,
        grid_plan,
        videos_csv=videos_csv,
        segment_dir=segment_dir,
        checkpoint_dir=tmp_path / "checkpoints",
        progress=False,
        device="cpu",
    )
    assert [r.spec.backbone for r in grid] == ["toy"] and selected == ("toy", "depth")
    assert isinstance(extractor[0].net.features[0], nn.Conv2d) and extractor[0].net.features[0].out_channels == 6
    split = video_split(videos_csv, 1, cfg.val_garments)
    metrics, _ = grid_metrics(grid, dict(zip(split.video_id, split.garment, strict=True)), 100, seed=0)
    table = paper_table(grid, "shape", metrics, list(TASK_CLASSES["shape"]))
    assert ("toy CNN (depth)", "cpdyn") in table.index  # its title, after the paper's rows it has none of
    out = tmp_path / "ablation"
    out.mkdir()
    save_selected(out, extractor, *selected, 1, grid_plan.train, {})
    loaded = load_extractors(out)
    net, state = loaded["shape"]
    assert net.backbone == "toy" and state["spec"]["backbone"] == "toy"
    for name, value in extractor[0].net.state_dict().items():
        assert torch.equal(net.state_dict()[name], value), name


def test_a_backbone_of_cpdyn_s_own_refuses_imagenet_weights_with_the_fix(toy_registered):
    net = models.GarmentNet("toy", "depth", {"shape": 5}, "16", "garment", "backbone", "shared")
    with pytest.raises(CpdynError, match="no ImageNet weights of toy.*set ablation.weights to none"):
        weights.load_backbone_weights(net, "imagenet", progress=False)


def mobilenet_trunk(tv, modality, pool):
    """docs/architecture.md's example: MobileNetV3's features, whose first convolution is nested (features[0][0])."""
    features = tv.features
    if modality == "depth":
        features[0][0] = nn.Conv2d(1, 16, kernel_size=3, stride=2, padding=1, bias=False)
    return features, tv.avgpool, 576


def test_a_torchvision_backbone_with_a_nested_first_conv_loads_its_weights_and_fine_tunes_that_conv(tmp_path):
    """The docs' MobileNet entry: on depth its new 1-channel conv (``features.0.0``) keeps its own initialisation
    and trains with the heads; every other trunk tensor comes from the torchvision state dict and stays frozen."""
    import torchvision

    from tests.recipes import paper_net

    entry = models.Backbone("mobilenet_v3_small", "MobileNetV3-S", mobilenet_trunk, True, "features.0.0.")
    models.register_backbone(entry)
    try:
        torch.manual_seed(7)
        state = torchvision.models.mobilenet_v3_small().state_dict()
        path = tmp_path / "mobilenet.pth"
        torch.save(state, path)
        net = paper_net("mobilenet_v3_small", "depth", {"shape": 5}, weights=str(path), head="16", pool="1")
        assert net.first_conv() is net.features[0][0] and net.first_conv().in_channels == 1
        assert models.first_conv_name(net.features) == "0.0"
        trunk = net.features.state_dict()
        assert torch.equal(trunk["0.1.weight"], state["features.0.1.weight"])  # the stem's batch norm: loaded
        assert torch.equal(trunk["12.0.weight"], state["features.12.0.weight"])
        trainable = {n for n, p in net.named_parameters() if p.requires_grad}
        assert {n for n in trainable if n.startswith("features.")} == {"features.0.0.weight"}
        assert net(torch.rand(2, 1, 64, 64))["shape"].shape == (2, 5)
        rgb = paper_net("mobilenet_v3_small", "rgb", {"shape": 5}, weights=str(path), head="16", pool="1")
        assert torch.equal(rgb.first_conv().weight, state["features.0.0.weight"])
    finally:
        del models.BACKBONES[entry.name]
