"""Step 4's LSTM arithmetic for short windows on a CPU, shared by training, step 5 and the stream.

The paper's LSTM runs every channel of a window's feature maps as one sequence: at 256 x 256
a batch of 32 windows is 8192 sequences of 3 steps with 225 features. torch's CPU LSTM
(oneDNN) spends most of its time outside the matrix products for such shapes. Here the layout
is feature-major (``[features, step, sequence]``: every product is one large matrix product
and every elementwise kernel runs over whole contiguous blocks), the backward pass is written
by hand, and under bf16 autocast the products run in bf16 (AMX) while state, gradients and
weights stay float32. ``tests/test_models.py`` checks it against ``nn.LSTM``, forward and
backward.

The elementwise work of a step (gates, cell state, their gradients) runs either as torch's eager
kernels (``fused=False``: about fifteen passes over the gate arrays per step and direction) or
as one pass of the fused cell ``lstm_cell.c`` (``fused=True``), which ``fused_cell`` builds with
the system C compiler on first use and loads with ctypes. Without a compiler the eager kernels
run, with a warning that says so.
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import os
import shutil
import subprocess
import tempfile
import warnings
from pathlib import Path

import torch
from torch import nn

CELL_SOURCE = Path(__file__).with_name("lstm_cell.c")
# compile with fast math (vectorised expf/tanhf from glibc's libmvec), link without it: gcc's
# -ffast-math link step would set flush-to-zero for the whole process
_COMPILE_FLAGS = ("-O3", "-march=native", "-ffast-math", "-fopenmp", "-fPIC")
_LINK_FLAGS = ("-shared", "-fopenmp")
_P, _L, _I = ctypes.c_void_p, ctypes.c_long, ctypes.c_int


def cell_cache_dir() -> Path:
    """Where the compiled cell is kept: ``$CPDYN_CACHE``, else ``$XDG_CACHE_HOME/cpdyn`` (``~/.cache/cpdyn``)."""
    if os.environ.get("CPDYN_CACHE"):
        return Path(os.environ["CPDYN_CACHE"])
    return Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "cpdyn"


def _cpu_identity() -> str:
    """The CPU's model and instruction-set flags (Linux), which ``-march=native`` compiles for."""
    import platform

    try:
        info = Path("/proc/cpuinfo").read_text().splitlines()
    except OSError:
        info = []
    keep = [line for line in info if line.startswith(("model name", "flags"))][:2]
    return "\n".join([platform.machine(), platform.processor(), *keep])


def _build_cell(compiler: str, out: Path) -> None:
    """Compile ``lstm_cell.c`` to the shared library ``out``, atomically (a killed build leaves no library)."""
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=out.parent) as tmp:
        obj, lib = Path(tmp) / "lstm_cell.o", Path(tmp) / out.name
        for cmd in (
            [compiler, *_COMPILE_FLAGS, "-c", str(CELL_SOURCE), "-o", str(obj)],
            [compiler, *_LINK_FLAGS, str(obj), "-o", str(lib), "-lm"],
        ):
            run = subprocess.run(cmd, capture_output=True, text=True)
            if run.returncode != 0:
                raise RuntimeError(f"{' '.join(cmd)} failed:\n{run.stderr.strip()[-2000:]}")
        os.replace(lib, out)


@functools.cache
def fused_cell() -> ctypes.CDLL | None:
    """The fused LSTM cell (``lstm_cell.c``) as a ctypes library, built once per source, compiler and
    flags into ``cell_cache_dir()``; None, with a warning, where it cannot be built (the window
    kernel then runs torch's eager elementwise kernels: the same results, slower)."""
    compiler = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    try:
        if compiler is None:
            raise RuntimeError("no C compiler found (cc, gcc or $CC)")
        version = subprocess.run([compiler, "--version"], capture_output=True, text=True).stdout
        # -march=native: a library built on another CPU (a shared home directory) is not reused
        key = hashlib.sha256(
            "\0".join([CELL_SOURCE.read_text(), version, _cpu_identity(), *_COMPILE_FLAGS, *_LINK_FLAGS]).encode()
        ).hexdigest()[:16]
        path = cell_cache_dir() / f"lstm_cell-{key}.so"
        if not path.is_file():
            _build_cell(compiler, path)
        lib = ctypes.CDLL(str(path))
    except (OSError, RuntimeError) as err:
        warnings.warn(
            f"cpdyn's fused LSTM cell ({CELL_SOURCE}) could not be built, so the LSTM runs torch's eager kernels "
            "(slower, same "
            f"results): {err}. Install a C compiler with OpenMP (Debian: apt-get install gcc) or point $CC at one.",
            stacklevel=2,
        )
        return None
    lib.cpdyn_lstm_forward_step.argtypes = [_P, _I, _P, _P, _P, _P, _P, _P, _I, _L, _L, _L, _L, _L, _L, _I]
    lib.cpdyn_lstm_backward_step.argtypes = [_P, _P, _P, _P, _I, _P, _P, _I, _P, _L, _L, _L, _L, _I]
    lib.cpdyn_lstm_forward_step.restype = lib.cpdyn_lstm_backward_step.restype = None
    return lib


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
    if (
        windows.device.type == "cpu"
        and torch.is_autocast_enabled("cpu")
        and torch.get_autocast_dtype("cpu") == torch.bfloat16
    ):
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
        at[..., : 3 * hidden, :].sigmoid_()
        at[..., 3 * hidden :, :].tanh_()
        i, f, o, g = at.unflatten(-2, (4, hidden)).unbind(-3)
        if t == 0:
            c = torch.mul(i, g, out=c_all[..., s, :])
        else:
            c = torch.addcmul(
                i * g, f, c_all[..., p, :], out=c_all[..., s, :]
            )  # without keep s == p: in place, elementwise
        k = torch.tanh(c, out=k_all[..., s, :])
        h32 = o * k
        h_all[..., s, :].copy_(h32)
    return h32, (a, c_all, k_all, h_all)


def _layer_forward(x, w_ih, w_hh, b_ih, b_hh, dtype, fused):
    """One LSTM layer over ``x`` ``[H, T, N]`` from zero state: the last hidden state ``[H, N]`` and what the
    backward pass needs (``_layer_backward``)."""
    hidden, steps, n = x.shape
    with torch.autocast(x.device.type, enabled=False):
        wi, wh, bias = kernel_weights(w_ih, w_hh, b_ih, b_hh, dtype)
        xg = x.to(dtype)
        proj = torch.mm(wi, xg.view(hidden, steps * n)).view(4 * hidden, steps, n)
        if fused is not None:  # the bias and the dtype's conversion in the cell's pass
            h, saved = _fused_recurrence(fused, proj, bias, wh)
        else:  # [4H, 1, 1] bias against the projections [4H, T, N]
            a = proj.add_(bias[:, :, None]) if proj.dtype == torch.float32 else proj.float().add_(bias[:, :, None])
            h, saved = lstm_recurrence(a, wh, keep=True)
    return h, (xg, wh, *saved)


def _layer_backward(dh, saved, fused):
    """The gradients of ``W_ih``, ``W_hh`` and the bias (torch's gate order) from ``dh`` ``[H, N]``, the gradient of
    ``_layer_forward``'s output, and what it ``saved``."""
    xg, wh, a, c_all, k_all, h_all = saved
    hidden, steps, n = xg.shape
    with torch.autocast(dh.device.type, enabled=False):
        if fused is not None:
            dag, db = _fused_backward(fused, dh, a, c_all, k_all, wh)
        else:
            dag, db = _eager_backward(dh, a, c_all, k_all, wh)
        dw_ih = torch.mm(dag.view(4 * hidden, steps * n), xg.view(hidden, steps * n).t()).float()
        dw_hh = torch.mm(dag[:, 1:].reshape(4 * hidden, -1), h_all[:, :-1].reshape(hidden, -1).t()).float()
    # back to torch's gate order: swapping g and o is its own inverse
    return ifog(dw_ih), ifog(dw_hh), ifog(db)


class _WindowLSTM(torch.autograd.Function):
    """One LSTM layer over short windows: the input projections of all steps are one matrix
    product, each step adds one recurrent product and a few whole-block elementwise kernels, and
    the weight gradients are two products over all steps."""

    @staticmethod
    def forward(ctx, x, w_ih, w_hh, b_ih, b_hh, dtype, fused):
        h, saved = _layer_forward(x, w_ih, w_hh, b_ih, b_hh, dtype, fused)
        ctx.fused = fused
        ctx.save_for_backward(*saved)
        return h

    @staticmethod
    def backward(ctx, dh):
        dw_ih, dw_hh, db = _layer_backward(dh, ctx.saved_tensors, ctx.fused)
        return None, dw_ih, dw_hh, db, db, None, None


class _StackedWindowLSTM(torch.autograd.Function):
    """M LSTM layers (their weights stacked along a leading member dimension), member m over the inputs
    ``xs[reads[m]]``: each member's arithmetic is ``_WindowLSTM``'s, so each member's output and gradients are the
    ones it gets alone, bit for bit; what the stack saves is the work around them (one autograd node, one
    optimiser step over four tensors, the batch built once for the members that read it)."""

    @staticmethod
    def forward(ctx, xs, reads, w_ih, w_hh, b_ih, b_hh, dtype, fused):
        outs, saved = [], []
        for m, r in enumerate(reads):
            h, kept = _layer_forward(xs[r], w_ih[m], w_hh[m], b_ih[m], b_hh[m], dtype, fused)
            outs.append(h)
            saved += kept
        ctx.fused, ctx.members = fused, len(reads)
        ctx.save_for_backward(*saved)
        return torch.stack(outs)

    @staticmethod
    def backward(ctx, dh):
        saved, per = ctx.saved_tensors, len(ctx.saved_tensors) // ctx.members
        grads = [_layer_backward(dh[m], saved[m * per : (m + 1) * per], ctx.fused) for m in range(ctx.members)]
        dw_ih, dw_hh, db = (torch.stack(g) for g in zip(*grads, strict=True))
        return None, None, dw_ih, dw_hh, db, db, None, None


def _eager_backward(dh, a, c_all, k_all, wh):
    """The pre-activation gradients ``[4H, T, N]`` in the products' dtype and their sums ``[4H]``,
    with torch's eager kernels."""
    dtype = wh.dtype
    hidden, steps, n = c_all.shape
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
    return dag, da.sum((1, 2))


def _is_bf16(t: torch.Tensor) -> int:
    return int(t.dtype == torch.bfloat16)


def _fused_recurrence(lib, proj, bias, wh):
    """``lstm_recurrence(proj + bias, wh, keep=True)`` with the fused cell: one pass per step over
    the input projections ``proj`` ``[4H, T, N]`` (in the products' dtype), writing the activations."""
    steps, n, hidden = proj.shape[1], proj.shape[2], wh.shape[1]
    a = torch.empty(proj.shape)
    c_all = torch.empty((hidden, steps, n))
    k_all = torch.empty_like(c_all)
    h_all = torch.empty((hidden, steps, n), dtype=wh.dtype)
    h_last = torch.empty((hidden, n))
    bias = bias.contiguous()
    threads = torch.get_num_threads()
    for t in range(steps):
        rec = torch.mm(wh, h_all[:, t - 1]).contiguous() if t > 0 else None
        h, h_row, h_off = (h_last, n, 0) if t == steps - 1 else (h_all, steps * n, t * n)
        lib.cpdyn_lstm_forward_step(
            proj.data_ptr(),
            _is_bf16(proj),
            bias.data_ptr(),
            rec.data_ptr() if rec is not None else None,
            a.data_ptr(),
            c_all.data_ptr(),
            k_all.data_ptr(),
            h.data_ptr(),
            _is_bf16(h),
            h_row,
            h_off,
            hidden,
            steps,
            n,
            t,
            threads,
        )
    return h_last, (a, c_all, k_all, h_all)


def _fused_backward(lib, dh, a, c_all, k_all, wh):
    """``_eager_backward`` with the fused cell: one pass per step, the bias gradient summed in the same pass."""
    hidden, steps, n = c_all.shape
    dag = torch.empty_like(a, dtype=wh.dtype)
    db = torch.zeros(4 * hidden)
    dc = torch.zeros((hidden, n))
    dh = dh.float().contiguous()
    threads = torch.get_num_threads()
    for t in range(steps - 1, -1, -1):
        lib.cpdyn_lstm_backward_step(
            a.data_ptr(),
            c_all.data_ptr(),
            k_all.data_ptr(),
            dh.data_ptr(),
            _is_bf16(dh),
            dc.data_ptr(),
            dag.data_ptr(),
            _is_bf16(dag),
            db.data_ptr(),
            hidden,
            steps,
            n,
            t,
            threads,
        )
        if t > 0:
            dh = torch.mm(wh.t(), dag[:, t]).contiguous()
    return dag, db


def window_lstm(x: torch.Tensor, lstm: nn.LSTM, fused: bool = True) -> torch.Tensor:
    """The last hidden state of the one-layer ``lstm`` over ``x`` ``[H, T, N]`` (feature-major:
    feature, step, sequence), from zero state: ``lstm(x.permute(1, 2, 0))[0][-1].T``, with the
    matrix products in bf16 under CPU bf16 autocast. ``fused``: the elementwise work in the fused
    cell where it is built (``fused_cell``), else torch's eager kernels."""
    lib = fused_cell() if fused and x.device.type == "cpu" else None
    # the dtype is read here, where the caller's autocast is visible (the Function turns it off)
    return _WindowLSTM.apply(
        x, lstm.weight_ih_l0, lstm.weight_hh_l0, lstm.bias_ih_l0, lstm.bias_hh_l0, gemm_dtype(x), lib
    )


def stacked_window_lstm(
    xs: torch.Tensor, reads: tuple[int, ...], weights: tuple[torch.Tensor, ...], fused: bool = True
) -> torch.Tensor:
    """``window_lstm`` of M layers at once: member m (its ``weights`` ``(W_ih, W_hh, b_ih, b_hh)`` each stacked
    ``[M, ...]``) over ``xs[reads[m]]`` (``xs`` ``[S, H, T, N]``: the inputs the members read, several members
    may read one): the last hidden states ``[M, H, N]``, each member's bit for bit what ``window_lstm`` gives it."""
    lib = fused_cell() if fused and xs.device.type == "cpu" else None
    return _StackedWindowLSTM.apply(xs, tuple(reads), *weights, gemm_dtype(xs), lib)


if __name__ == "__main__":  # make setup: build the fused cell once, so that no stage waits for it
    lib = fused_cell()
    print(
        f"fused LSTM cell: {lib._name}"
        if lib is not None
        else "fused LSTM cell: not built (see the warning); the LSTM runs torch's eager kernels"
    )
