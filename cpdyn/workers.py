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


def process_pool(workers: int) -> ProcessPoolExecutor:
    """A ``ProcessPoolExecutor`` of ``workers`` processes that die with their parent."""
    return ProcessPoolExecutor(max_workers=workers, initializer=die_with_parent)
