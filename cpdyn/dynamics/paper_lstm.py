"""The paper's LSTM (step 4): the next frame's feature map from a window of feature maps, and its loss."""

from __future__ import annotations

import torch
from torch import nn

from cpdyn.dynamics.lstm_kernel import gemm_dtype, kernel_weights, stacked_window_lstm, window_lstm
from cpdyn.errors import CpdynError


def auto_kernel(device: torch.device) -> str:
    """The kernel ``FeatureLSTM``'s ``auto`` runs on ``device``: the fused cell on a CPU, torch's LSTM elsewhere
    (cuDNN on a GPU)."""
    return "fused" if device.type == "cpu" else "torch"


def check_map_size(h: int, w: int, map_hw: int) -> None:
    """A ``ValueError`` unless feature maps of ``h`` x ``w`` fit an LSTM of input size ``map_hw``."""
    if h * w != map_hw:
        raise ValueError(f"feature maps of {h}x{w} do not match the LSTM's size {map_hw}")


class FeatureLSTM(nn.Module):
    """Predicts the next frame's feature map from a window of feature maps (the paper's LSTM).

    A window ``[B, T, C, H, W]`` is viewed as ``[time=T, batch=B*C, H*W]``: every channel is one
    sequence of ``H*W`` features, as the original code treats AlexNet's 256 channels as the batch.
    One LSTM layer with input and hidden size ``H*W`` (225 at 256 x 256); the last output goes
    through ReLU and back to ``[B, C, H, W]``.

    ``kernel``: ``torch`` runs ``nn.LSTM`` itself (the original code; cuDNN on a GPU); ``window``
    runs the same layer, with the same parameters, through ``window_lstm`` (hand-written backward,
    bf16 matrix products under bf16 autocast), several times faster on a CPU, with torch's eager
    elementwise kernels; ``fused`` is ``window`` with the elementwise work of each step in one
    pass of the compiled cell (``lstm_kernel.fused_cell``; ``window`` where no C compiler is
    found); ``auto`` picks ``fused`` on a CPU and ``torch`` elsewhere.
    """

    KERNELS = ("auto", "torch", "window", "fused")
    CHUNK_ELEMENTS = 1 << 21  # gate elements per window_lstm call

    def __init__(self, map_hw: int, kernel: str = "auto"):
        super().__init__()
        if kernel not in self.KERNELS:
            raise CpdynError(f"LSTM kernel {kernel!r}: use one of {', '.join(self.KERNELS)}")
        self.map_hw = map_hw
        self.kernel = kernel
        self.lstm = nn.LSTM(map_hw, map_hw, num_layers=1)

    def step_weights(self, dtype: torch.dtype = torch.float32) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(W_ih, W_hh, b_ih + b_hh)`` in ``lstm_recurrence``'s gate order (i, f, o, g), the weight
        matrices in ``dtype`` and the bias as a float32 column, for inference outside ``forward``
        (a stream projects each frame once and reuses the projection in every window)."""
        with torch.no_grad():
            return kernel_weights(
                self.lstm.weight_ih_l0, self.lstm.weight_hh_l0, self.lstm.bias_ih_l0, self.lstm.bias_hh_l0, dtype
            )

    def forward(self, windows: torch.Tensor, kernel: str | None = None) -> torch.Tensor:
        b, t, c, h, w = windows.shape
        check_map_size(h, w, self.map_hw)
        kernel = kernel or self.kernel
        if kernel == "auto":
            kernel = auto_kernel(windows.device)
        if kernel == "torch":
            seq = windows.permute(1, 0, 2, 3, 4).reshape(t, b * c, h * w)
            out, _ = self.lstm(seq)
            return torch.relu(out[-1]).reshape(b, c, h, w)
        # feature-major [H*W, T, b*C] per chunk of b windows (column j*C + c: channel c of window
        # j); chunks bound the kernel's float32 gate arrays [4H, T, b*C] at any batch size
        dtype = gemm_dtype(windows)
        step = max(1, self.CHUNK_ELEMENTS // (4 * h * w * c))
        out = []
        for chunk in windows.split(step):
            last = window_lstm(feature_major(chunk, dtype), self.lstm, fused=kernel == "fused")
            out.append(maps_of(last, chunk.shape))
        return out[0] if len(out) == 1 else torch.cat(out)


def feature_major(windows: torch.Tensor, dtype: torch.dtype) -> torch.Tensor:
    """Windows ``[B, T, C, h, w]`` as the window kernel's input ``[h*w, T, B*C]`` in ``dtype`` (column j*C + c:
    channel c of window j), in one pass."""
    b, t, c, h, w = windows.shape
    x = torch.empty((h * w, t, b * c), dtype=dtype, device=windows.device)
    x.view(h, w, t, b, c).copy_(windows.permute(3, 4, 1, 0, 2))
    return x


def maps_of(last: torch.Tensor, shape: torch.Size) -> torch.Tensor:
    """The kernel's last hidden states ``[..., h*w, B*C]`` of windows of ``shape`` ``[B, T, C, h, w]`` as the
    predicted feature maps ``[..., B, C, h, w]`` (after the ReLU)."""
    b, _, c, h, w = shape
    lead = last.shape[:-2]
    dims = len(lead)
    order = (*range(dims), dims + 2, dims + 3, dims, dims + 1)
    return torch.relu(last).view(*lead, h, w, b, c).permute(order)


class FeatureLSTMStack(nn.Module):
    """M ``FeatureLSTM``s of one feature-map size as one module, their LSTM weights stacked along a leading member
    dimension (``weight_ih_l0`` ``[M, 4H, H]``, ...), trained together on the CPU through the fused cell
    (``lstm_kernel.stacked_window_lstm``): each member computes what it computes alone (bit for bit where the
    batch is one of ``FeatureLSTM``'s chunks; a stack does not split a batch), and the stack pays for the work
    around it once (``cpdyn.dynamics.train.train_lstm_stack``)."""

    NAMES = ("weight_ih_l0", "weight_hh_l0", "bias_ih_l0", "bias_hh_l0")

    def __init__(self, members: list[FeatureLSTM]):
        super().__init__()
        if len({m.map_hw for m in members}) != 1:
            raise ValueError("a FeatureLSTMStack's members read feature maps of one size")
        self.map_hw = members[0].map_hw
        for name in self.NAMES:
            value = torch.stack([getattr(m.lstm, name).detach() for m in members]).clone()
            self.register_parameter(name, nn.Parameter(value))

    def forward(self, windows: torch.Tensor, reads: tuple[int, ...]) -> torch.Tensor:
        """``windows`` ``[S, B, T, C, h, w]``: the batches the members read (member m reads ``windows[reads[m]]``)
        -> the predicted feature maps ``[M, B, C, h, w]``."""
        shape = windows.shape[1:]
        check_map_size(shape[-2], shape[-1], self.map_hw)
        dtype = gemm_dtype(windows)
        xs = torch.stack([feature_major(batch, dtype) for batch in windows])
        last = stacked_window_lstm(xs, reads, tuple(getattr(self, name) for name in self.NAMES))
        return maps_of(last, shape)

    def member(self, m: int) -> FeatureLSTM:
        """Member ``m`` as a ``FeatureLSTM`` of its own (its weights copied, on the CPU)."""
        lstm = FeatureLSTM(self.map_hw)
        with torch.no_grad():
            for name in self.NAMES:
                getattr(lstm.lstm, name).copy_(getattr(self, name)[m].cpu())
        return lstm


def window_index(lengths: dict[str, int], window: int) -> list[tuple[str, int]]:
    """(video_id, t) of every window: input frames t .. t+window-1, target frame t+window."""
    return [(v, t) for v, n in lengths.items() for t in range(n - window)]


def window_loss(
    pred_maps: torch.Tensor,
    target_maps: torch.Tensor,
    logits: torch.Tensor,
    labels: torch.Tensor,
    ce_weight: float,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The paper's loss per window, averaged over the windows of a batch:
    ``sum-MSE(predicted, features of frame t+3) + 1000 * CE(classifier(predicted), label)``.

    Returns (loss, sum-MSE per window, CE per window), both averaged over the batch. With one
    window per batch this is exactly the original ``mse(reduction='sum') + 1000 * criterion``.
    """
    b = pred_maps.shape[0]
    sum_mse = (pred_maps.float() - target_maps.float()).pow(2).reshape(b, -1).sum(1).mean()
    ce = nn.functional.cross_entropy(logits.float(), labels)
    return sum_mse + ce_weight * ce, sum_mse, ce
