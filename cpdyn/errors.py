"""The one exception type users see: its message says what is wrong, in which file, and what to do."""


class CpdynError(Exception):
    pass


class ParamError(CpdynError, ValueError):
    """A parameter (params.yaml, a notebook's parameters cell, a CLI option) out of its range: a
    ``CpdynError`` for the user, a ``ValueError`` for code that checks values."""


class FilesystemError(CpdynError):
    """An ordinary fault of the filesystem (no permission, read-only, full, a link loop, a path that is
    not text), naming the path and what to do."""


class DiskFullError(FilesystemError):
    """No space left where cpdyn writes: the path, the bytes free on its file system and the fix."""


_FIXES = {
    "EACCES": "permission denied: choose a folder you can write (or read), or fix its permissions",
    "EPERM": "operation not permitted: choose a folder you can write, or fix its permissions",
    "EROFS": "the file system is read-only: choose an output folder on a writable disk",
    "ENOSPC": "no space left on the device: free some space or write to another disk, then rerun",
    "EDQUOT": "the disk quota is exceeded: free some space or write to another disk, then rerun",
    "ELOOP": "too many levels of symbolic links (a link loop): remove or fix the link",
    "ENOTDIR": "a part of the path is a file, not a folder: choose another path",
    "ENAMETOOLONG": "the file name is too long: choose a shorter path",
    "EMFILE": "too many open files: raise the limit (ulimit -n) or use fewer workers",
    "EIO": "input/output error: the disk or network share failed; check it and rerun",
}


def _printable(text: str) -> str:
    """``text`` with the bytes ``os.fsdecode`` could not decode shown as escapes (it can then be printed)."""
    return text.encode("utf-8", "backslashreplace").decode("ascii", "backslashreplace")


def bytes_free(path) -> int | None:
    """The bytes free for an unprivileged user on the file system that holds ``path`` (its nearest existing
    folder); None where that cannot be read."""
    import os
    import shutil

    here = os.path.abspath(os.fspath(path))
    while not os.path.exists(here) and os.path.dirname(here) != here:
        here = os.path.dirname(here)
    try:
        return shutil.disk_usage(here).free
    except OSError:
        return None


# how torch.save reports a full disk: a RuntimeError from its zip writer, not an OSError
# ("[enforce fail at inline_container.cc:672] . unexpected pos 1962176 vs 1962064", "file write failed")
TORCH_WRITE_FAILURES = ("unexpected pos", "file write failed", "PytorchStreamWriter failed writing")


def is_disk_full(exc: BaseException) -> bool:
    """``exc`` says the disk is full: an ``OSError`` ENOSPC or EDQUOT, or torch.save's RuntimeError for a write
    that stopped short (with its chained ``basic_ios::clear: iostream error``)."""
    import errno

    if isinstance(exc, OSError):
        return exc.errno in (errno.ENOSPC, errno.EDQUOT)
    return isinstance(exc, RuntimeError) and any(m in str(exc) for m in TORCH_WRITE_FAILURES)


def disk_full_error(path, exc: BaseException, atomic: bool = True) -> DiskFullError:
    """The named error for a write to ``path`` that found its disk full (``is_disk_full(exc)``); ``atomic``: the
    write was cpdyn's atomic one, so nothing half-written was kept."""
    free = bytes_free(path)
    room = f"{free} bytes free on its file system" if free is not None else "its file system is full"
    return DiskFullError(
        f"{path}: no space left on the device ({room}): free some space or write to another disk, then rerun"
        + (" (nothing half-written was kept)" if atomic else "")
    )


def describe_os_error(exc: BaseException) -> str | None:
    """The one-line message for an ordinary filesystem fault (``OSError`` with one of the errnos above, or a
    path that cannot be written as UTF-8 text), naming the path; None for anything else (a bug)."""
    import errno

    if isinstance(exc, UnicodeEncodeError) and exc.encoding.lower().replace("-", "") == "utf8":
        bad = exc.object[exc.start : exc.end] if isinstance(exc.object, str) else ""
        if any("\udc80" <= ch <= "\udcff" for ch in bad):  # os.fsdecode's escapes for bytes that are not UTF-8
            fix = "rename the file or folder with UTF-8 characters"
            return f"{_printable(exc.object)}: the path is not valid UTF-8 text; {fix}"
        return None
    if not isinstance(exc, OSError) or exc.errno is None:
        return None
    if is_disk_full(exc) and exc.filename is not None:
        return str(disk_full_error(exc.filename, exc, atomic=False))
    fix = _FIXES.get(errno.errorcode.get(exc.errno, ""))
    if fix is None:
        return None
    where = exc.filename if exc.filename is not None else "a file"
    if exc.filename2 is not None:
        where = f"{exc.filename} -> {exc.filename2}"
    return f"{where}: {fix}"


def check_path_text(path, what: str) -> None:
    """``path`` (a source or output folder) must be UTF-8 text: it is written into manifests and reports."""
    text = str(path)
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        raise FilesystemError(
            f"{_printable(text)}: the {what} path is not valid UTF-8 text; rename it with UTF-8 characters"
        ) from None


# how the dynamic loader says that a shared library did not fit in memory (``ulimit -v``, an exhausted machine)
LOW_MEMORY_SIGNS = ("failed to map segment", "cannot allocate memory", "cannot map zero-fill pages")


def describe_import_error(exc: BaseException) -> str | None:
    """The one line for an ``ImportError`` of a library that did not fit in memory (torch's ``libtorch_cpu.so:
    failed to map segment from shared object`` under ``ulimit -v``), with the error's own text; None for any
    other."""
    if not isinstance(exc, ImportError) or not any(m in str(exc).lower() for m in LOW_MEMORY_SIGNS):
        return None
    return (
        "torch could not be loaded, probably for lack of memory (a limit such as ulimit -v, or a machine out of "
        f"memory): free memory or raise the limit, then rerun ({exc})"
    )


BUG_LINE = (
    "This is a bug in cpdyn, not a problem with your input or params.yaml: please report it with the "
    "traceback above and the command that ran."
)


def _raised_in_cpdyn(tb) -> bool:
    """True when the innermost frames of traceback ``tb`` include cpdyn's own code."""
    import os

    package = os.path.dirname(os.path.abspath(__file__)) + os.sep
    while tb is not None:
        if os.path.abspath(tb.tb_frame.f_code.co_filename).startswith(package):
            return True
        tb = tb.tb_next
    return False


def show_errors_plainly() -> None:
    """In a notebook (a stage run by papermill, or JupyterLab): a ``CpdynError`` shows as its message
    alone, the last thing the cell prints, instead of a traceback through cpdyn's code. Any other
    exception raised inside cpdyn keeps its traceback, followed by a line saying that it is a bug
    (an error in the cell's own code is shown as usual). The cell still fails, so papermill and
    ``dvc repro`` stop with a non-zero exit. Outside IPython this does nothing."""
    try:
        from IPython import get_ipython
    except ImportError:  # pragma: no cover
        return
    shell = get_ipython()
    if shell is None:
        return

    def show(shell, etype, value, tb, tb_offset=None):
        fault = describe_os_error(value)
        memory = describe_import_error(value)
        if issubclass(etype, CpdynError):
            stb = [f"{etype.__name__}: {value}"]
        elif fault is not None:
            stb = [f"{'DiskFullError' if is_disk_full(value) else 'FilesystemError'}: {fault}"]
        elif memory is not None:
            stb = [f"MemoryError: {memory}"]
        else:
            stb = shell.InteractiveTB.structured_traceback(etype, value, tb, tb_offset=tb_offset)
            if _raised_in_cpdyn(tb):
                stb = [*stb, BUG_LINE]
        shell._showtraceback(etype, value, stb)
        return stb

    shell.set_custom_exc((Exception,), show)


def run_command(prog: str, func, *args) -> int:
    """Run a command's ``func(*args)`` and return its exit status, a failure as one line on stderr that starts with
    ``prog``: a ``CpdynError``, an ordinary fault of the filesystem and a lack of memory while loading torch as
    their message (status 2), Ctrl-C as "interrupted" (130), anything else as its traceback and a line saying that
    it is a bug in cpdyn (70)."""
    import sys
    import traceback

    try:
        return func(*args)
    except CpdynError as exc:
        message = str(exc)
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:
        message = describe_import_error(exc) or describe_os_error(exc)
        if message is None:
            traceback.print_exc()
            print(
                f"{prog}: internal error: this is a bug in cpdyn, not a problem with your input; "
                "please report it with the command and the traceback above",
                file=sys.stderr,
            )
            return 70
    print(f"{prog}: error: {message}", file=sys.stderr)
    return 2
