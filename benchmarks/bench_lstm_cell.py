"""The LSTM's fused C cell against torch's own compiler, side by side in one run.

    python benchmarks/bench_lstm_cell.py [--batch 32] [--map 3] [--repeats 20]

One LSTM layer over windows of 3 feature maps, forward + backward, as step 4 trains it: a batch of
``--batch`` windows of AlexNet's 256 channels is ``batch * 256`` sequences of ``map * map`` features
(3 x 3 at the CPU profile's 64 px input, 15 x 15 at the paper's 256 px). Under bf16 autocast, median
milliseconds per step of:

* ``window_lstm`` with the fused C cell (``cpdyn/dynamics/lstm_cell.c``, the default on a CPU);
* ``window_lstm`` with torch's eager elementwise kernels (no C cell);
* a plain LSTM written in torch ops, compiled by ``torch.compile`` (TorchInductor's C++ backend, which
  fuses the elementwise work of forward and backward into generated loops).

The rule kept in ``docs/benchmarks.md``: if the compiled cell is within 10 % of the C cell, the C cell
goes; otherwise it stays.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import torch
from torch import nn

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from cpdyn.dynamics.lstm_kernel import fused_cell, window_lstm  # noqa: E402


def plain_lstm(x: torch.Tensor, w_ih, w_hh, b_ih, b_hh) -> torch.Tensor:
    """The last hidden state over ``x`` ``[H, T, N]`` (feature-major), from zero state, in plain torch ops."""
    hidden, steps, n = x.shape
    proj = torch.mm(w_ih, x.reshape(hidden, steps * n)).view(4 * hidden, steps, n) + (b_ih + b_hh)[:, None, None]
    h = c = None
    for t in range(steps):
        a = proj[:, t] if h is None else proj[:, t] + torch.mm(w_hh, h)
        i, f, g, o = a.float().chunk(4)
        i, f, o, g = torch.sigmoid(i), torch.sigmoid(f), torch.sigmoid(o), torch.tanh(g)
        c = i * g if c is None else f * c + i * g
        h = o * torch.tanh(c)
    return h


def timed(fn, repeats: int) -> float:
    for _ in range(3):
        fn()
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return 1000 * statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--map", type=int, default=3, help="feature-map side (3 at 64 px input, 15 at 256 px)")
    ap.add_argument("--repeats", type=int, default=20)
    args = ap.parse_args()
    torch.manual_seed(0)
    features, sequences = args.map * args.map, args.batch * 256
    lstm = nn.LSTM(features, features)
    x = torch.randn(features, 3, sequences)
    weights = (lstm.weight_ih_l0, lstm.weight_hh_l0, lstm.bias_ih_l0, lstm.bias_hh_l0)
    compiled = torch.compile(plain_lstm)

    def step(run):
        def go():
            lstm.zero_grad(set_to_none=True)
            with torch.autocast("cpu", dtype=torch.bfloat16):
                h = run()
            h.float().square().mean().backward()

        return go

    t0 = time.perf_counter()
    step(lambda: compiled(x, *weights))()
    compile_s = time.perf_counter() - t0
    with torch.autocast("cpu", dtype=torch.bfloat16):
        ref = window_lstm(x, lstm, fused=False).float()
        out = compiled(x, *weights).float()
    rows = [
        ("window_lstm, fused C cell", step(lambda: window_lstm(x, lstm, fused=True))),
        ("window_lstm, eager kernels", step(lambda: window_lstm(x, lstm, fused=False))),
        ("plain LSTM, torch.compile (Inductor C++)", step(lambda: compiled(x, *weights))),
    ]
    if fused_cell() is None:
        print("the fused C cell could not be built here: its row runs the eager kernels", file=sys.stderr)
    print(
        f"LSTM layer, {sequences} sequences of {features} features, 3 steps, bf16 autocast, forward + backward, "
        f"{torch.get_num_threads()} threads, torch {torch.__version__} (compile: {compile_s:.0f} s; "
        f"max |h| difference compiled vs window_lstm {float((out - ref).abs().max()):.1e}):"
    )
    times = {name: timed(fn, args.repeats) for name, fn in rows}
    c_cell = times[rows[0][0]]
    for name, ms in times.items():
        print(f"  {name:42s} {ms:8.2f} ms   {ms / c_cell:5.2f}x the C cell")
    ratio = times[rows[2][0]] / c_cell
    verdict = "within 10 %: the C cell can go" if ratio <= 1.10 else "more than 10 % slower: the C cell stays"
    print(f"compiled / C cell = {ratio:.2f} ({verdict})")


if __name__ == "__main__":
    main()
