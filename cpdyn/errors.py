"""The one exception type users see: its message says what is wrong, in which file, and what to do."""


class CpdynError(Exception):
    pass


class ParamError(CpdynError, ValueError):
    """A parameter (params.yaml, a notebook's parameters cell, a CLI option) out of its range: a
    ``CpdynError`` for the user, a ``ValueError`` for code that checks values."""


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
        if issubclass(etype, CpdynError):
            stb = [f"{etype.__name__}: {value}"]
        else:
            stb = shell.InteractiveTB.structured_traceback(etype, value, tb, tb_offset=tb_offset)
            if _raised_in_cpdyn(tb):
                stb = [*stb, BUG_LINE]
        shell._showtraceback(etype, value, stb)
        return stb

    shell.set_custom_exc((Exception,), show)
