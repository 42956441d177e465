"""Networks of steps 3-4: tensor shapes, the paper's classifier and loss, weight loading."""

import os

import pytest
import torch
import torchvision
from torch import nn

from cpdyn.dynamics import lstm_kernel
from cpdyn.dynamics.frozen_head import fold_linear_head, frozen_classifier
from cpdyn.dynamics.lstm_kernel import lstm_recurrence
from cpdyn.dynamics.paper_lstm import FeatureLSTM, window_loss
from cpdyn.errors import CpdynError
from cpdyn.models import make_head
from tests.recipes import paper_net

TASKS = {"shape": 5, "weight": 3}


def _linear_sizes(head):
    return [(m.in_features, m.out_features) for m in head]


@pytest.mark.slow
def test_alexnet_depth_at_256_matches_the_original_code():
    net = paper_net("alexnet", "depth", TASKS, head="paper")
    conv = net.first_conv()
    assert (conv.in_channels, conv.out_channels, conv.kernel_size, conv.stride, conv.padding, conv.bias) == (
        1,
        64,
        (7, 7),
        (2, 2),
        (3, 3),
        None,
    )
    x = torch.rand(2, 1, 256, 256)
    with torch.no_grad():
        fmap = net.features(x)
        assert fmap.shape == (2, 256, 15, 15)
        assert torch.flatten(net.pool(fmap), 1).shape == (2, 9216)
        logits = net(x)
    assert logits["shape"].shape == (2, 5) and logits["weight"].shape == (2, 3)
    # exactly three Linear layers 9216 -> 9216 -> 512 -> n, nothing in between
    for task, n in TASKS.items():
        head = net.heads[task]
        assert all(isinstance(m, nn.Linear) for m in head)
        assert _linear_sizes(head) == [(9216, 9216), (9216, 512), (512, n)]


def test_lstm_on_the_paper_feature_maps_and_at_the_default_size():
    lstm = FeatureLSTM(225)
    assert (lstm.lstm.input_size, lstm.lstm.hidden_size, lstm.lstm.num_layers) == (225, 225, 1)
    out = lstm(torch.rand(1, 3, 256, 15, 15))
    assert out.shape == (1, 256, 15, 15) and (out >= 0).all()  # ReLU on the last output
    # default profile: 128 x 128 input gives 256 x 7 x 7 maps
    net = paper_net("alexnet", "depth", TASKS, head="1024,256")
    with torch.no_grad():
        fmap = net.features(torch.rand(4, 1, 128, 128))
    assert fmap.shape == (4, 256, 7, 7)
    lstm = FeatureLSTM(49)
    pred = lstm(torch.stack([fmap[:3], fmap[1:]]))
    assert pred.shape == (2, 256, 7, 7)
    assert net.classify(pred, "weight").shape == (2, 3)


def test_the_lstm_treats_every_channel_as_one_sequence():
    # the original: [3, 256, 225] is [time, batch=channels, features]; one window in a batch must not see another
    lstm = FeatureLSTM(4)
    a, b = torch.rand(1, 3, 5, 2, 2), torch.rand(1, 3, 5, 2, 2)
    both = lstm(torch.cat([a, b]))
    assert torch.allclose(both[0], lstm(a)[0], atol=1e-6) and torch.allclose(both[1], lstm(b)[0], atol=1e-6)
    seq = a[0].reshape(3, 5, 4)
    out, _ = lstm.lstm(seq)
    assert torch.allclose(lstm(a)[0], torch.relu(out[-1]).reshape(5, 2, 2), atol=1e-6)


def _lstm_loss_and_grads(lstm, windows, target, kernel, bf16=False):
    lstm.zero_grad()
    with torch.autocast("cpu", torch.bfloat16, enabled=bf16):
        out = lstm(windows, kernel=kernel)
    (out.float() - target).pow(2).sum().backward()
    return out.detach().float(), [p.grad.clone() for p in lstm.parameters()]


@pytest.mark.parametrize("kernel", ["window", "fused"])
@pytest.mark.parametrize("side", [2, 5])
def test_the_window_kernel_is_torchs_lstm_forward_and_backward(side, kernel):
    # the hand-written kernel against nn.LSTM itself: same outputs, same parameter gradients
    torch.manual_seed(0)
    lstm = FeatureLSTM(side * side)
    windows, target = torch.randn(6, 3, 8, side, side), torch.rand(6, 8, side, side)
    ref, ref_grads = _lstm_loss_and_grads(lstm, windows, target, "torch")
    out, grads = _lstm_loss_and_grads(lstm, windows, target, kernel)
    assert torch.allclose(out, ref, atol=1e-6)
    for g, r in zip(grads, ref_grads, strict=True):
        assert torch.allclose(g, r, rtol=1e-4, atol=1e-5)
    # bf16 matrix products: close, not equal (float32 state and gradients)
    out16, grads16 = _lstm_loss_and_grads(lstm, windows, target, kernel, bf16=True)
    assert (out16 - ref).abs().max() < 2e-2 and (out16 - ref).abs().max() > 0
    for g, r in zip(grads16, ref_grads, strict=True):
        assert (g - r).norm() / r.norm() < 3e-2
    # windows are split into chunks of CHUNK_ELEMENTS gates: any split gives the same result
    small = FeatureLSTM(side * side)
    small.load_state_dict(lstm.state_dict())
    small.CHUNK_ELEMENTS = 1
    chunked, chunked_grads = _lstm_loss_and_grads(small, windows, target, kernel)
    assert torch.allclose(chunked, out, atol=1e-6)
    assert all(torch.allclose(a, b, rtol=1e-4, atol=1e-6) for a, b in zip(chunked_grads, grads, strict=True))


def test_the_fused_cell_is_built_here_and_matches_the_eager_kernels():
    assert lstm_kernel.fused_cell() is not None  # the suite's machine has a C compiler: the fast path is the one tested
    torch.manual_seed(3)
    lstm = FeatureLSTM(25)
    windows, target = torch.randn(4, 3, 16, 5, 5), torch.rand(4, 16, 5, 5)
    for bf16 in (False, True):
        eager, eager_grads = _lstm_loss_and_grads(lstm, windows, target, "window", bf16)
        fused, fused_grads = _lstm_loss_and_grads(lstm, windows, target, "fused", bf16)
        # the same arithmetic and roundings; only the exp/tanh implementations differ (float32 ulps)
        assert (fused - eager).abs().max() < (2e-3 if bf16 else 1e-6)
        for g, r in zip(fused_grads, eager_grads, strict=True):
            assert (g - r).norm() / r.norm() < (1e-2 if bf16 else 1e-5)


def test_auto_runs_the_fused_cell_on_a_cpu(monkeypatch):
    from cpdyn.dynamics import paper_lstm as models

    seen = []
    monkeypatch.setattr(
        models, "window_lstm", lambda x, lstm, fused: seen.append(fused) or torch.zeros(x.shape[0], x.shape[2])
    )
    FeatureLSTM(4)(torch.rand(2, 3, 8, 2, 2))
    FeatureLSTM(4, kernel="window")(torch.rand(2, 3, 8, 2, 2))
    assert seen == [True, False]


def test_without_a_compiler_the_lstm_warns_and_runs_the_eager_kernels(monkeypatch, tmp_path):
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    monkeypatch.setenv("CPDYN_CACHE", str(tmp_path / "cache"))
    with pytest.warns(UserWarning, match="could not be built.*C compiler"):
        assert lstm_kernel.fused_cell.__wrapped__() is None
    assert not (tmp_path / "cache").exists() or not any((tmp_path / "cache").iterdir())  # nothing half-built left
    # the kernel then runs torch's eager elementwise kernels: the same results
    monkeypatch.setattr(lstm_kernel, "fused_cell", lambda: None)
    torch.manual_seed(4)
    lstm, windows = FeatureLSTM(4), torch.randn(2, 3, 8, 2, 2)
    with torch.no_grad():
        assert torch.equal(lstm(windows, kernel="fused"), lstm(windows, kernel="window"))


@pytest.mark.slow
def test_the_fused_cell_is_built_into_the_cache_once(monkeypatch, tmp_path):
    monkeypatch.setenv("CPDYN_CACHE", str(tmp_path))
    lib = lstm_kernel.fused_cell.__wrapped__()
    built = list(tmp_path.glob("lstm_cell-*.so"))
    assert lib is not None and len(built) == 1
    stamp = built[0].stat().st_mtime_ns
    lstm_kernel.fused_cell.__wrapped__()
    assert built[0].stat().st_mtime_ns == stamp and list(tmp_path.iterdir()) == built  # reused, no temporary files left
    # built with -march=native: another CPU (a shared home directory) gets its own build
    monkeypatch.setattr(lstm_kernel, "_cpu_identity", lambda: "another cpu")
    assert lstm_kernel.fused_cell.__wrapped__() is not None and len(list(tmp_path.glob("lstm_cell-*.so"))) == 2


def test_lstm_recurrence_without_keeping_steps_gives_the_same_state():
    torch.manual_seed(1)
    a = torch.randn(4 * 3, 4, 7)
    w = torch.randn(4 * 3, 3)
    kept, saved = lstm_recurrence(a.clone(), w, keep=True)
    assert saved[1].shape == (3, 4, 7)  # every step's cell state kept for the backward pass
    projections = list(a.clone().unbind(1))
    running, _ = lstm_recurrence(projections, w, keep=False)
    assert torch.allclose(kept, running, atol=1e-6)  # the same arithmetic up to the products' strides
    assert all(
        torch.equal(p, q) for p, q in zip(projections, a.unbind(1))
    )  # a stream's projections are left as they were
    # independent LSTMs stacked on a leading dimension run as if alone
    b, v = torch.randn(4 * 3, 4, 7), torch.randn(4 * 3, 3)
    both, _ = lstm_recurrence(torch.stack([a, b]), torch.stack([w, v]))
    assert torch.allclose(both[0], running, atol=1e-6) and torch.allclose(
        both[1], lstm_recurrence(b.clone(), v)[0], atol=1e-6
    )


@pytest.mark.parametrize(
    "backbone,side",
    [
        pytest.param("alexnet", 96, marks=pytest.mark.slow),
        pytest.param("alexnet", 256, marks=pytest.mark.slow),
        ("resnet18", 96),
        pytest.param("vgg16", 64, marks=pytest.mark.slow),
    ],
)
def test_the_frozen_classifier_folds_pooling_and_head_into_one_linear(backbone, side):
    net = paper_net(backbone, "depth", TASKS, head="64,32").eval()
    with torch.no_grad():
        maps = torch.relu(torch.randn((3, *net.features(torch.rand(1, 1, side, side)).shape[1:])))
        for task in TASKS:
            folded = frozen_classifier(net, task, tuple(maps.shape[1:]))
            assert isinstance(folded.linear, nn.Linear) and folded.linear.in_features == maps[0].numel()
            assert torch.allclose(folded(maps), net.classify(maps, task), rtol=1e-4, atol=1e-5)
    # a head with ReLU between its layers does not fold: the network's own classify is used
    relu = paper_net("alexnet", "depth", TASKS, head="relu-dropout").eval()
    assert not isinstance(fold_linear_head(relu.heads["shape"]), nn.Linear)
    maps = torch.rand(2, 256, 5, 5)
    with torch.no_grad():
        assert torch.equal(frozen_classifier(relu, "shape", (256, 5, 5))(maps), relu.classify(maps, "shape"))


@pytest.mark.parametrize("backbone", [pytest.param("vgg16", marks=pytest.mark.slow), "resnet18"])
def test_the_same_depth_adaptation_for_every_backbone(backbone):
    net = paper_net(backbone, "depth", {"shape": 5}, head="64")
    conv = net.first_conv()
    assert (conv.in_channels, conv.out_channels, conv.kernel_size, conv.stride, conv.padding, conv.bias) == (
        1,
        64,
        (7, 7),
        (2, 2),
        (3, 3),
        None,
    )
    with torch.no_grad():
        assert net(torch.rand(2, 1, 64, 64))["shape"].shape == (2, 5)
    rgb = paper_net(backbone, "rgb", {"shape": 5}, head="64")
    assert rgb.first_conv().in_channels == 3


def test_heads():
    assert _linear_sizes(make_head(100, 3, "32,8")) == [(100, 32), (32, 8), (8, 3)]
    relu = make_head(100, 3, "relu-dropout")
    assert sum(isinstance(m, nn.ReLU) for m in relu) == 2 and sum(isinstance(m, nn.Dropout) for m in relu) == 2
    with pytest.raises(CpdynError, match="ablation.head"):
        make_head(100, 3, "wide")


def test_window_loss_is_the_papers_formula():
    torch.manual_seed(0)
    pred, target = torch.rand(1, 256, 15, 15), torch.rand(1, 256, 15, 15)
    logits, label = torch.randn(1, 5), torch.tensor([3])
    loss, sum_mse, ce = window_loss(pred, target, logits, label, ce_weight=1000.0)
    # the original: mse(reduction='sum')(pred.view(1, -1), target.view(1, -1)) + 1000 * criterion(logits, label)
    original = nn.MSELoss(reduction="sum")(pred.view(1, -1), target.view(1, -1)) + 1000 * nn.CrossEntropyLoss()(
        logits, label
    )
    assert loss.item() == pytest.approx(original.item(), rel=1e-6)
    assert sum_mse.item() == pytest.approx(((pred - target) ** 2).sum().item(), rel=1e-6)
    assert ce.item() == pytest.approx(-torch.log_softmax(logits, 1)[0, 3].item(), rel=1e-6)
    # a batch averages the per-window losses
    p2, t2, l2, y2 = torch.rand(2, 4, 3, 3), torch.rand(2, 4, 3, 3), torch.randn(2, 5), torch.tensor([0, 4])
    batch, _, _ = window_loss(p2, t2, l2, y2, ce_weight=10)
    single = [
        window_loss(p2[i : i + 1], t2[i : i + 1], l2[i : i + 1], y2[i : i + 1], ce_weight=10)[0] for i in range(2)
    ]
    assert batch.item() == pytest.approx(sum(s.item() for s in single) / 2, rel=1e-6)


@pytest.fixture(scope="module")
def resnet_state(tmp_path_factory):
    torch.manual_seed(123)
    model = torchvision.models.resnet18()
    path = tmp_path_factory.mktemp("weights") / "resnet18_mine.pth"
    torch.save(model.state_dict(), path)
    return path, model.state_dict()


def test_loading_a_local_torchvision_state_dict(resnet_state):
    path, state = resnet_state
    net = paper_net("resnet18", "depth", TASKS, weights=str(path), head="64", seed=5)
    trunk = net.features.state_dict()
    # features = conv1, bn1, relu, maxpool, layer1..4: layer1 is index 4
    assert torch.equal(trunk["4.0.conv1.weight"], state["layer1.0.conv1.weight"])
    assert torch.equal(trunk["7.1.bn2.running_var"], state["layer4.1.bn2.running_var"])
    assert net.first_conv().weight.shape == (64, 1, 7, 7)  # new, not from the 3-channel dict
    # the paper's fine-tuning: only the new first conv and the classifier train
    trainable = {n for n, p in net.named_parameters() if p.requires_grad}
    assert "features.0.weight" in trainable
    assert not any(n.startswith("features.") and n != "features.0.weight" for n in trainable)
    assert {n.split(".")[0] for n in trainable} == {"features", "heads"}
    rgb = paper_net("resnet18", "rgb", TASKS, weights=str(path), head="64")
    assert torch.equal(rgb.first_conv().weight, state["conv1.weight"])
    assert not any(p.requires_grad for p in rgb.features.parameters())
    scratch = paper_net("resnet18", "depth", TASKS, weights="none", head="64")
    assert all(p.requires_grad for p in scratch.parameters())  # random init: the whole network trains


def test_a_saved_cpdyn_network_loads_back(tmp_path):
    net = paper_net("alexnet", "depth", {"shape": 5}, head="16", seed=3)
    path = tmp_path / "net.pth"
    torch.save(net.state_dict(), path)
    again = paper_net("alexnet", "depth", {"shape": 5}, weights=str(path), head="16", seed=99)
    assert all(torch.equal(a, b) for a, b in zip(net.state_dict().values(), again.state_dict().values(), strict=True))


def test_bad_weight_files_get_clear_errors(tmp_path):
    with pytest.raises(CpdynError, match="does not exist"):
        paper_net("resnet18", "depth", TASKS, weights=str(tmp_path / "missing.pth"))
    wrong = tmp_path / "wrong.pth"
    torch.save({"conv.weight": torch.zeros(3)}, wrong)
    with pytest.raises(CpdynError, match=r"wrong\.pth is not a torchvision resnet18 state dict"):
        paper_net("resnet18", "depth", TASKS, weights=str(wrong))
    junk = tmp_path / "junk.pth"
    junk.write_text("not a tensor file")
    with pytest.raises(CpdynError, match="not a readable PyTorch state dict"):
        paper_net("resnet18", "depth", TASKS, weights=str(junk))


def test_imagenet_weights_come_from_torch_home_and_say_where_to_put_them(tmp_path, monkeypatch, resnet_state):
    path, state = resnet_state
    monkeypatch.setenv("TORCH_HOME", str(tmp_path))

    def offline(*args, **kwargs):
        raise OSError("network is unreachable")

    monkeypatch.setattr(torch.hub, "download_url_to_file", offline)
    url = torchvision.models.ResNet18_Weights.DEFAULT.url
    target = tmp_path / "hub" / "checkpoints" / os.path.basename(url)
    with pytest.raises(CpdynError) as err:
        paper_net("resnet18", "rgb", TASKS, weights="imagenet")
    assert str(target) in str(err.value) and url in str(err.value)
    # with the file in place, torchvision's weights API reads it (no download)
    target.parent.mkdir(parents=True, exist_ok=True)
    torch.save(state, target)
    net = paper_net("resnet18", "rgb", TASKS, weights="imagenet", head="64")
    assert torch.equal(net.first_conv().weight, state["conv1.weight"])


def test_the_papers_linear_head_folds_into_one_linear():
    from cpdyn.dynamics.frozen_head import fold_linear_head

    torch.manual_seed(0)
    head = make_head(64, 5, "32,16")
    folded = fold_linear_head(head)
    assert isinstance(folded, nn.Linear) and (folded.in_features, folded.out_features) == (64, 5)
    x = torch.randn(7, 64)
    assert torch.allclose(folded(x), head(x), atol=1e-5)
    relu = make_head(64, 5, "relu-dropout")
    assert fold_linear_head(relu) is relu  # activations: not foldable
