"""Step 4's arithmetic for a stack of M models of one kind: every weight has a leading model dimension and every
product is one batched matrix product over the M models, so that a stack costs about as many operations as one
model (step 4's small networks are bound by the per-operation overhead on a CPU, not by arithmetic). The
recurrent layer is written from its gate equations, as torch documents them for ``nn.GRU`` (whose parameters
it takes, stacked), so that a stack member computes what the single model computes, within
float rounding (``tests/test_stacked.py``)."""

from __future__ import annotations

import torch

# Above this many multiply-adds per model, a stacked linear layer runs one matrix product per model: for
# such sizes the work, not the call, dominates, and on a CPU ``addmm`` forward and backward took 45 ms for three
# models where one ``baddbmm`` took 60 (1280 x 1296 inputs, 128 outputs, one thread). Below it one batched
# product saves M - 1 calls of each kernel.
PER_MODEL_PRODUCTS = 1 << 24


def linear(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
    """``x @ W^T + b`` per model: ``x`` ``[M, ..., in]``, ``weight`` ``[M, out, in]``, ``bias`` ``[M, out]``."""
    m, *middle, width = x.shape
    rows = x.reshape(m, -1, width)
    if rows.shape[1] * width * weight.shape[1] > PER_MODEL_PRODUCTS:
        y = torch.stack([torch.addmm(bias[i], rows[i], weight[i].t()) for i in range(m)])
    else:
        y = torch.baddbmm(bias[:, None, :], rows, weight.transpose(1, 2))
    return y.view(m, *middle, weight.shape[1])


def gru(x: torch.Tensor, w_ih: torch.Tensor, w_hh: torch.Tensor, b_ih: torch.Tensor, b_hh: torch.Tensor):
    """One GRU layer (torch's equations and gate order r, z, n) over ``x`` ``[M, B, T, D]`` from a zero state:
    the outputs ``[M, B, T, H]``. The gates are split, not sliced, and the steps unbound: the backward of a
    slice writes a zero tensor of the whole input first, which made these memory-bound steps 2x slower."""
    m, b, _, _ = x.shape
    hidden = w_hh.shape[-1]
    steps = linear(x, w_ih, b_ih).unbind(2)  # every step's input projection at once: T x [M, B, 3H]
    w_hh_t = w_hh.transpose(1, 2)
    h = x.new_zeros(m, b, hidden)
    out = []
    for gx in steps:
        xr, xz, xn = gx.split(hidden, -1)
        hr, hz, hn = torch.baddbmm(b_hh[:, None, :], h, w_hh_t).split(hidden, -1)
        r, z = torch.sigmoid(xr + hr), torch.sigmoid(xz + hz)
        n = torch.tanh(xn + r * hn)
        h = (1 - z) * n + z * h
        out.append(h)
    return torch.stack(out, 2)
