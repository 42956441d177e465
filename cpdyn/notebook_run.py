"""``python -m cpdyn.notebook_run -k python3 IN OUT -p ...``: papermill's own command line, with its options, as
the DVC stages run their notebooks. It differs from the ``papermill`` command in one thing: when a cell fails,
it prints what the notebook shows of the error (for a ``CpdynError`` its one-line message, which names the file
and the fix; for a bug in cpdyn its traceback and a line saying so) instead of papermill's own traceback through
click and nbclient, and exits 1. The executed notebook (``OUT``) holds the same error."""

from __future__ import annotations

import sys


def main(argv: list[str] | None = None) -> int:
    import click
    from papermill.cli import papermill
    from papermill.exceptions import PapermillExecutionError, strip_color

    try:
        papermill.main(args=argv, prog_name="papermill", standalone_mode=False)
    except PapermillExecutionError as err:
        print(
            f"\nThe notebook stopped at cell In [{err.exec_count}]; the executed notebook holds the same error:",
            file=sys.stderr,
        )
        print(strip_color("\n".join(err.traceback)), file=sys.stderr)
        return 1
    except click.exceptions.Exit as err:
        return err.exit_code
    except click.ClickException as err:
        err.show()
        return err.exit_code
    except click.exceptions.Abort:
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
