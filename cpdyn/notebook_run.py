"""``python -m cpdyn.notebook_run -k python3 IN OUT -p ...``: papermill's own command line, with its options, as
the DVC stages run their notebooks. It differs from the ``papermill`` command in three things:

* when a cell fails, it prints what the notebook shows of the error (for a ``CpdynError`` its one-line message,
  which names the file and the fix; for a bug in cpdyn its traceback and a line saying so) instead of
  papermill's own traceback through click and nbclient, and exits 1 (2 for a full disk: ``DiskFullError``).
  The executed notebook (``OUT``) holds the same error;
* Ctrl-C (SIGINT) or a SIGTERM stops the kernel and prints one line (interrupted, the stage not finished,
  rerun ``dvc repro``) instead of the tracebacks of papermill's and the kernel's sockets, and exits 130;
* a full disk met by papermill itself (writing ``OUT``) is one line naming the file and the bytes free, exit 2;
  torch that could not be loaded for lack of memory is one line too, exit 2.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys

INTERRUPTED = (
    "interrupted: the notebook's kernel is stopped and the stage did not finish, so DVC records none of its "
    "outputs; rerun dvc repro to run it again (a training stage resumes from its last checkpoint)"
)


def _kernels_of(pid: int) -> list[int]:
    """The process ids of the kernels this process started (its children: papermill runs one), from /proc."""
    children = []
    try:
        entries = os.listdir("/proc")
    except OSError:  # not Linux: the kernel exits by itself when it sees its parent gone (JPY_PARENT_PID)
        return children
    for entry in entries:
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as fh:
                fields = fh.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            children.append(int(entry))
    return children


def _connection_file(pid: int) -> str | None:
    """The connection file a kernel was started with (``-f FILE`` on its command line, from /proc), or None."""
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as fh:
            args = fh.read().decode(errors="replace").split("\0")
    except OSError:
        return None
    return args[args.index("-f") + 1] if "-f" in args[:-1] else None


def _stop(signum, frame):
    """On SIGINT or SIGTERM: stop the kernel (it runs in a session of its own, so the terminal's Ctrl-C does not
    reach it) and remove its connection file, say so in one line, and exit 130 without unwinding
    papermill's sockets (whose cleanup prints tracebacks when a poll is interrupted)."""
    for child in _kernels_of(os.getpid()):
        connection_file = _connection_file(child)
        try:
            os.killpg(child, signal.SIGKILL)  # the kernel and anything it started
        except OSError:
            try:
                os.kill(child, signal.SIGKILL)
            except OSError:
                pass
        if connection_file is not None:  # a shutdown removes it; a killed kernel leaves it
            with contextlib.suppress(OSError):
                os.remove(connection_file)
    print(f"\n{INTERRUPTED}", file=sys.stderr, flush=True)
    os._exit(130)


def main(argv: list[str] | None = None) -> int:
    import click
    from papermill.cli import papermill
    from papermill.exceptions import PapermillExecutionError, strip_color

    from cpdyn.errors import describe_import_error, disk_full_error, is_disk_full

    signal.signal(signal.SIGINT, _stop)
    signal.signal(signal.SIGTERM, _stop)
    try:
        papermill.main(args=argv, prog_name="papermill", standalone_mode=False)
    except PapermillExecutionError as err:
        memory = describe_import_error(ImportError(err.evalue)) if err.ename == "ImportError" else None
        if memory is not None:  # raised before the notebook could show it plainly: torch's import
            print(f"\nMemoryError: {memory}", file=sys.stderr)
            return 2
        print(
            f"\nThe notebook stopped at cell In [{err.exec_count}]; the executed notebook holds the same error:",
            file=sys.stderr,
        )
        print(strip_color("\n".join(err.traceback)), file=sys.stderr)
        return 2 if err.ename == "DiskFullError" else 1
    except click.exceptions.Exit as err:
        return err.exit_code
    except click.ClickException as err:
        err.show()
        return err.exit_code
    except click.exceptions.Abort:
        return 130
    except (OSError, RuntimeError) as err:
        if not is_disk_full(err):
            raise
        where = getattr(err, "filename", None) or os.getcwd()  # papermill writing the executed notebook
        print(f"DiskFullError: {disk_full_error(where, err, atomic=False)}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
