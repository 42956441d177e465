"""Step 4's LSTM arithmetic for short windows on a CPU, shared by training, step 5 and the stream.

The paper's LSTM runs every channel of a window's feature maps as one sequence: at 256 x 256
a batch of 32 windows is 8192 sequences of 3 steps with 225 features. torch's CPU LSTM
(oneDNN) spends most of its time outside the matrix products for such shapes. Here the layout
is feature-major (``[features, step, sequence]``: every product is one large matrix product
and every elementwise kernel runs over whole contiguous blocks), the backward pass is written
by hand, and under bf16 autocast the products run in bf16 (AMX) while state, gradients and
weights stay float32. ``tests/test_models.py`` checks it against ``nn.LSTM``, forward and
backward.
"""
from __future__ import annotations

import torch
from torch import nn


# gate order of torch's LSTM weights (i, f, g, o) -> the order the window kernel computes in
# (i, f, o, g): the three sigmoid gates are one contiguous block, the tanh gate another
_IFOG = (0, 1, 3, 2)


def ifog(w: torch.Tensor) -> torch.Tensor:
    return torch.cat([w.chunk(4)[k] for k in _IFOG])


def kernel_weights(w_ih: torch.Tensor, w_hh: torch.Tensor, b_ih: torch.Tensor, b_hh: torch.Tensor, dtype: torch.dtype):
    """An ``nn.LSTM`` layer's ``(W_ih, W_hh, b_ih + b_hh)`` in the kernel's gate order (i, f, o, g):
    the matrices in the products' ``dtype``, the bias float32 as a column ``[4H, 1]``."""
    return ifog(w_ih).to(dtype), ifog(w_hh).to(dtype), ifog(b_ih + b_hh).float()[:, None]


def gemm_dtype(windows: torch.Tensor) -> torch.dtype:
    """bf16 for the window kernel's matrix products under CPU bf16 autocast (AMX), else float32."""
    if windows.device.type == "cpu" and torch.is_autocast_enabled("cpu") and torch.get_autocast_dtype("cpu") == torch.bfloat16:
        return torch.bfloat16
    return torch.float32


def lstm_recurrence(a, w_hh: torch.Tensor, keep: bool = False):
    """The LSTM recurrence over a short sequence from zero state, feature-major.

    ``a``: the input projections ``W_ih x_t + b_ih + b_hh`` of the T steps of N sequences, float32,
    gate rows in (i, f, o, g) order: a tensor ``[..., 4H, T, N]``, or (without ``keep``) a list of
    T tensors ``[..., 4H, N]``. ``w_hh``: ``[..., 4H, H]`` in the same order, in the dtype of the
    matrix products (bf16 or float32); leading dimensions are independent LSTMs run together (a
    stream's shape and weight LSTMs). Returns the last hidden state ``[..., H, N]`` (float32) and,
    with ``keep``, what the backward pass needs: ``a`` overwritten with the gate activations, the
    cell states and ``tanh(c)`` ``[..., H, T, N]`` (float32) and the hidden states ``[..., H, T, N]``
    in the products' dtype. Without ``keep`` the projections are left as they were (a stream reuses
    them in the next windows) and only the running step is kept. The first step has no recurrent
    product (h_0 = 0) and no forget term (c_0 = 0).
    """
    steps = a.shape[-2] if isinstance(a, torch.Tensor) else len(a)
    first = a[..., 0, :] if isinstance(a, torch.Tensor) else a[0]
    lead, n, hidden = first.shape[:-2], first.shape[-1], w_hh.shape[-1]
    kept = steps if keep else 1
    c_all = torch.empty((*lead, hidden, kept, n), device=first.device)
    k_all = torch.empty_like(c_all)
    h_all = torch.empty((*lead, hidden, kept, n), dtype=w_hh.dtype, device=first.device)
    scratch = None if keep else torch.empty_like(first)
    h32 = None
    for t in range(steps):
        src = a[..., t, :] if isinstance(a, torch.Tensor) else a[t]
        s, p = (t, t - 1) if keep else (0, 0)
        at = src if keep else scratch
        if t > 0:
            recurrent = torch.matmul(w_hh, h_all[..., p, :])
            at = at.add_(recurrent) if keep else torch.add(src, recurrent, out=scratch)
        elif not keep:
            at.copy_(src)
        at[..., :3 * hidden, :].sigmoid_()
        at[..., 3 * hidden:, :].tanh_()
        i, f, o, g = at.unflatten(-2, (4, hidden)).unbind(-3)
        if t == 0:
            c = torch.mul(i, g, out=c_all[..., s, :])
        else:
            c = torch.addcmul(i * g, f, c_all[..., p, :], out=c_all[..., s, :])  # without keep s == p: in place, elementwise
        k = torch.tanh(c, out=k_all[..., s, :])
        h32 = o * k
        h_all[..., s, :].copy_(h32)
    return h32, (a, c_all, k_all, h_all)


class _WindowLSTM(torch.autograd.Function):
    """One LSTM layer over short windows: the input projections of all steps are one matrix
    product, each step adds one recurrent product and a few whole-block elementwise kernels, and
    the weight gradients are two products over all steps."""

    @staticmethod
    def forward(ctx, x, w_ih, w_hh, b_ih, b_hh, dtype):
        hidden, steps, n = x.shape
        with torch.autocast(x.device.type, enabled=False):
            wi, wh, bias = kernel_weights(w_ih, w_hh, b_ih, b_hh, dtype)
            bias = bias[:, :, None]  # [4H, 1, 1] against the projections [4H, T, N]
            xg = x.to(dtype)
            a = torch.mm(wi, xg.view(hidden, steps * n)).view(4 * hidden, steps, n)
            a = a.add_(bias) if a.dtype == torch.float32 else a.float().add_(bias)
            h, saved = lstm_recurrence(a, wh, keep=True)
        ctx.gemm_dtype = dtype
        ctx.save_for_backward(xg, wh, *saved)
        return h

    @staticmethod
    def backward(ctx, dh):
        xg, wh, a, c_all, k_all, h_all = ctx.saved_tensors
        dtype = ctx.gemm_dtype
        hidden, steps, n = xg.shape
        with torch.autocast(dh.device.type, enabled=False):
            da = torch.empty_like(a)
            dag = da if dtype == torch.float32 else torch.empty_like(a, dtype=dtype)  # da for the products
            dh, dc = dh.float(), None
            for t in range(steps - 1, -1, -1):
                i, f, o, g = a[:, t].view(4, hidden, n).unbind(0)
                da_i, da_f, da_o, da_g = da[:, t].view(4, hidden, n).unbind(0)
                k = k_all[:, t]
                dct = torch.ops.aten.tanh_backward(dh * o, k)
                if dc is not None:
                    dct += dc
                torch.ops.aten.sigmoid_backward.grad_input(dh * k, o, grad_input=da_o)
                torch.ops.aten.sigmoid_backward.grad_input(dct * g, i, grad_input=da_i)
                torch.ops.aten.tanh_backward.grad_input(dct * i, g, grad_input=da_g)
                if t > 0:
                    torch.ops.aten.sigmoid_backward.grad_input(dct * c_all[:, t - 1], f, grad_input=da_f)
                else:
                    da_f.zero_()  # c_0 = 0: no forget term at the first step
                if dag is not da:
                    dag[:, t].copy_(da[:, t])
                if t > 0:
                    dc = dct * f
                    dh = torch.mm(wh.t(), dag[:, t]).float()
            db = da.sum((1, 2))
            dw_ih = torch.mm(dag.view(4 * hidden, steps * n), xg.view(hidden, steps * n).t()).float()
            dw_hh = torch.mm(dag[:, 1:].reshape(4 * hidden, -1), h_all[:, :-1].reshape(hidden, -1).t()).float()
            db = ifog(db)  # back to torch's gate order: swapping g and o is its own inverse
        return None, ifog(dw_ih), ifog(dw_hh), db, db, None


def window_lstm(x: torch.Tensor, lstm: nn.LSTM) -> torch.Tensor:
    """The last hidden state of the one-layer ``lstm`` over ``x`` ``[H, T, N]`` (feature-major:
    feature, step, sequence), from zero state: ``lstm(x.permute(1, 2, 0))[0][-1].T``, with the
    matrix products in bf16 under CPU bf16 autocast."""
    # the dtype is read here, where the caller's autocast is visible (the Function turns it off)
    return _WindowLSTM.apply(x, lstm.weight_ih_l0, lstm.weight_hh_l0, lstm.bias_ih_l0, lstm.bias_hh_l0, gemm_dtype(x))
