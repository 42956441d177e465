"""How a stage notebook shows an error: a CpdynError as its message alone, an exception raised inside
cpdyn with its traceback and a line saying it is a bug, an error in the cell's own code as usual."""

import json
import re

import nbformat
import pytest

from cpdyn.errors import BUG_LINE
from tests.tiny_project import REPO, run

pytestmark = pytest.mark.slow  # three papermill kernels

SETUP = "from cpdyn.errors import show_errors_plainly\nshow_errors_plainly()"


@pytest.mark.parametrize(
    "cell, first_line, bug",
    [
        (
            "from cpdyn import config\nconfig.load('segment', 'nope.yaml')",
            r"ParamError: nope\.yaml: no such params file; pass the params\.yaml of the cpdyn checkout",
            False,
        ),
        (
            "raise OSError(28, 'No space left on device', '/data/build/x.csv')  # a full disk, wherever it is met",
            r"DiskFullError: /data/build/x\.csv: no space left on the device \(\d+ bytes free on its file system\): "
            r"free some space or write to another disk, then rerun",
            False,
        ),
        ("from cpdyn.continuous import moving_average\nmoving_average([1.0, 2.0])", None, True),
        ("undefined_name + 1", None, False),
    ],
    ids=["cpdyn-error", "filesystem-fault", "bug-in-cpdyn", "error-in-the-cell"],
)
def test_a_notebook_error_is_shown_as_the_user_needs_it(tmp_path, cell, first_line, bug):
    nb = nbformat.v4.new_notebook()
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    nb.cells = [nbformat.v4.new_code_cell(SETUP), nbformat.v4.new_code_cell(cell)]
    nbformat.write(nb, tmp_path / "in.ipynb")
    done = run(["papermill", "-k", "python3", str(tmp_path / "in.ipynb"), str(tmp_path / "out.ipynb")], REPO)
    assert done.returncode != 0
    executed = json.loads((tmp_path / "out.ipynb").read_text())
    errors = [o for c in executed["cells"] for o in c.get("outputs", []) if o["output_type"] == "error"]
    assert len(errors) == 1
    shown = errors[0]["traceback"]
    if first_line:
        assert len(shown) == 1 and re.fullmatch(first_line, shown[0]), shown  # the line alone
    else:
        assert len(shown) > 1  # a real traceback
    assert (shown[-1] == BUG_LINE) is bug


def test_a_stage_with_a_bad_param_ends_with_the_param_error_alone(tmp_path):
    done = run(
        [
            "papermill",
            "-k",
            "python3",
            "notebooks/02_segment.ipynb",
            str(tmp_path / "out.ipynb"),
            "-p",
            "overrides",
            '{"input_px": "big"}',
            "-p",
            "out_dir",
            str(tmp_path / "seg"),
            "-p",
            "metrics_path",
            str(tmp_path / "m.json"),
        ],
        REPO,
    )
    assert done.returncode != 0 and not (tmp_path / "seg").exists()
    last = [line for line in (done.stdout + done.stderr).splitlines() if line.strip()][-1]
    assert last == (
        "ParamError: params.yaml with overrides input_px: segment.input_px must be a whole number, got 'big'; "
        "fix it there (or in the overrides)"
    )
