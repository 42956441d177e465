"""Step 4's arithmetic for a stack of M models of one kind: every weight has a leading model dimension and every
product is one batched matrix product over the M models, so that a stack costs about as many operations as one
model (step 4's small networks are bound by the per-operation overhead on a CPU, not by arithmetic). The
recurrent layers are written from their gate equations, as torch documents them for ``nn.GRU`` and ``nn.LSTM``
(whose parameters they take, stacked), so that a stack member computes what the single model computes, within
float rounding (``tests/test_stacked.py``)."""

from __future__ import annotations

import torch


def linear(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
    """``x @ W^T + b`` per model: ``x`` ``[M, ..., in]``, ``weight`` ``[M, out, in]``, ``bias`` ``[M, out]``."""
    m, *middle, width = x.shape
    y = torch.baddbmm(bias[:, None, :], x.reshape(m, -1, width), weight.transpose(1, 2))
    return y.view(m, *middle, weight.shape[1])


def gru(x: torch.Tensor, w_ih: torch.Tensor, w_hh: torch.Tensor, b_ih: torch.Tensor, b_hh: torch.Tensor):
    """One GRU layer (torch's equations and gate order r, z, n) over ``x`` ``[M, B, T, D]`` from a zero state:
    the outputs ``[M, B, T, H]``."""
    m, b, t, _ = x.shape
    hidden = w_hh.shape[-1]
    gi = linear(x, w_ih, b_ih)  # every step's input projection at once: [M, B, T, 3H]
    w_hh_t = w_hh.transpose(1, 2)
    h = x.new_zeros(m, b, hidden)
    out = []
    for step in range(t):
        gh = torch.baddbmm(b_hh[:, None, :], h, w_hh_t)
        gx = gi[:, :, step]
        rz = torch.sigmoid(gx[..., : 2 * hidden] + gh[..., : 2 * hidden])
        r, z = rz[..., :hidden], rz[..., hidden:]
        n = torch.tanh(gx[..., 2 * hidden :] + r * gh[..., 2 * hidden :])
        h = (1 - z) * n + z * h
        out.append(h)
    return torch.stack(out, 2)


def lstm_last(x: torch.Tensor, w_ih: torch.Tensor, w_hh: torch.Tensor, b_ih: torch.Tensor, b_hh: torch.Tensor):
    """One LSTM layer (torch's equations and gate order i, f, g, o) over ``x`` ``[M, T, N, D]`` (N sequences of T
    steps per model) from a zero state: the last step's output ``[M, N, H]``."""
    m, t, n, d = x.shape
    hidden = w_hh.shape[-1]
    gi = torch.baddbmm((b_ih + b_hh)[:, None, :], x.reshape(m, t * n, d), w_ih.transpose(1, 2)).view(m, t, n, -1)
    w_hh_t = w_hh.transpose(1, 2)
    h = c = None
    for step in range(t):
        gates = gi[:, step] if h is None else gi[:, step] + torch.bmm(h, w_hh_t)
        sig = torch.sigmoid(gates)
        i, f, o = sig[..., :hidden], sig[..., hidden : 2 * hidden], sig[..., 3 * hidden :]
        g = torch.tanh(gates[..., 2 * hidden : 3 * hidden])
        c = i * g if c is None else f * c + i * g
        h = o * torch.tanh(c)
    return h
