"""The one exception type users see: its message says what is wrong, in which file, and what to do."""


class CpdynError(Exception):
    pass


class ParamError(CpdynError, ValueError):
    """A parameter (params.yaml, a notebook's parameters cell, a CLI option) out of its range: a
    ``CpdynError`` for the user, a ``ValueError`` for code that checks values."""


def show_errors_plainly() -> None:
    """In a notebook (a stage run by papermill, or JupyterLab): a ``CpdynError`` shows as its message
    alone, the last thing the cell prints, instead of a traceback through cpdyn's code. The cell still
    fails, so papermill and ``dvc repro`` stop with a non-zero exit. Other exceptions (bugs) keep their
    traceback. Outside IPython this does nothing."""
    try:
        from IPython import get_ipython
    except ImportError:  # pragma: no cover
        return
    shell = get_ipython()
    if shell is None:
        return

    def plain(shell, etype, value, tb, tb_offset=None):
        stb = [f"{etype.__name__}: {value}"]
        shell._showtraceback(etype, value, stb)
        return stb

    shell.set_custom_exc((CpdynError,), plain)
