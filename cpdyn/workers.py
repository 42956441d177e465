"""Process pools whose workers never outlive the command that started them."""

from __future__ import annotations

import signal
from concurrent.futures import ProcessPoolExecutor


def die_with_parent() -> None:
    """Pool worker initializer (Linux): the kernel kills this worker when its parent dies, even by SIGKILL."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # not glibc: workers end when they find the pipe to the parent closed
        pass


def process_pool(workers: int, start: str | None = None, torch_threads: int | None = None) -> ProcessPoolExecutor:
    """A ``ProcessPoolExecutor`` of ``workers`` processes that die with their parent. ``start``: the
    multiprocessing start method (None: the platform's; ``spawn`` for workers that train with torch, whose
    thread pools do not survive a fork); ``torch_threads``: the torch intra-op threads of each worker."""
    import multiprocessing

    context = multiprocessing.get_context(start) if start else None
    return ProcessPoolExecutor(
        max_workers=workers, mp_context=context, initializer=_init_worker, initargs=(torch_threads,)
    )


def _init_worker(torch_threads: int | None) -> None:
    die_with_parent()
    if torch_threads is not None:
        import torch

        torch.set_num_threads(torch_threads)
