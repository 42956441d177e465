"""Atomic output: a killed run leaves no half-written file that looks complete, and a full disk is one named
error (``DiskFullError``: the path, the bytes free there, the fix) whichever writer met it."""

from __future__ import annotations

import contextlib
import errno
import json
import os
import shutil
import tempfile
from pathlib import Path

from cpdyn.errors import FilesystemError, disk_full_error, is_disk_full


@contextlib.contextmanager
def disk_full_named(path: Path):
    """Inside the block, a full disk (an ``OSError`` ENOSPC/EDQUOT, or torch.save's RuntimeError) met while
    writing ``path`` is raised as ``DiskFullError`` naming it; anything else passes unchanged."""
    try:
        yield
    except (OSError, RuntimeError) as err:
        if is_disk_full(err):
            raise disk_full_error(path, err) from None
        raise


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, suffix: str = ""):
    """Yield a temporary path beside ``path``; move it into place only if the block succeeds."""
    path = Path(path)
    with disk_full_named(path):
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp" + suffix, dir=path.parent)
        os.close(fd)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp's 0600 would make outputs private
        try:
            yield Path(tmp)
            os.replace(tmp, path)
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)


@contextlib.contextmanager
def atomic_dir(path: str | os.PathLike):
    """Yield a temporary directory beside ``path``; it replaces ``path`` only if the block succeeds. Two
    processes writing one ``path`` at once both succeed, and the last to finish leaves its folder there."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise FilesystemError(
            f"{path} is a file, where cpdyn writes a folder: move the file away or choose another path"
        )
    with disk_full_named(path):
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent))
        try:
            yield tmp
            _replace_dir(tmp, path)
        finally:
            if tmp.exists():
                shutil.rmtree(tmp, ignore_errors=True)


def _replace_dir(tmp: Path, path: Path) -> None:
    """Move the folder ``tmp`` to ``path``, whatever folder is there. What is found at ``path`` is first moved into a
    fresh directory no other process knows, so a writer that put its folder at ``path`` between our two renames
    is moved aside in turn, never raced."""
    asides = []
    try:
        while True:
            try:
                os.replace(tmp, path)
                return
            except OSError as err:
                if err.errno not in (errno.ENOTEMPTY, errno.EEXIST):
                    raise
            aside = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".old", dir=path.parent))
            asides.append(aside)
            with contextlib.suppress(FileNotFoundError):  # another writer moved it aside first
                os.replace(path, aside / path.name)
    finally:
        for aside in asides:
            shutil.rmtree(aside, ignore_errors=True)


def write_text(path: str | os.PathLike, text: str) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def write_json(path: str | os.PathLike, obj) -> None:
    write_text(path, json.dumps(obj, indent=2, sort_keys=True) + "\n")


def write_csv(path: str | os.PathLike, frame) -> None:
    """Write a pandas DataFrame as CSV, atomically."""
    with atomic_path(path, ".csv") as tmp:
        frame.to_csv(tmp, index=False)
