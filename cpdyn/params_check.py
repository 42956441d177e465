"""``dvc repro``'s first stage: every section and key of params.yaml checked before any stage can be skipped.

    python -m cpdyn.params_check params.yaml --out build/params_checked.txt

``config.check_params`` builds every section (unknown keys with "did you mean", missing keys, types, ranges, a
key DVC never compares); then the lists of ``ablation:`` are checked against the registries
(``ablation.grid.plan``: backbones, modalities, tasks, extractors, select, the backbones' own rates; ``lstm.models``
is checked by its config against the model registry), each unknown name with "did you mean". The marker it writes
holds the same bytes every time, so that the stages after it rerun only for their own params.
"""

from __future__ import annotations

import argparse
from pathlib import Path

MARKER = "params.yaml checked: every section and key is one cpdyn reads\n"


def check(params_path: str | Path, out: str | Path | None = None) -> dict:
    """Every check of ``params_path``, the first fault a ``ParamError``; writes ``MARKER`` to ``out`` when they
    pass. Returns section -> its config."""
    from cpdyn import config
    from cpdyn.ablation.grid import plan
    from cpdyn.dynamics.registry import check_models

    configs = config.check_params(params_path)
    plan(configs["ablation"], None)  # the folds are checked against the data by the stage
    check_models(configs["lstm"].models)  # step 4's models, by the registry's names
    if out:
        from cpdyn.atomic import write_text

        write_text(Path(out), MARKER)
    return configs


def main(argv: list[str] | None = None) -> int:
    from cpdyn.errors import run_command

    ap = argparse.ArgumentParser(prog="python -m cpdyn.params_check", description=__doc__.splitlines()[0])
    ap.add_argument("params", nargs="?", default="params.yaml")
    ap.add_argument("--out", help="write a constant marker file here when the params are valid")
    args = ap.parse_args(argv)

    def run():
        check(args.params, args.out)
        print(f"{args.params}: every section and key is valid")
        return 0

    return run_command("cpdyn check-params", run)


if __name__ == "__main__":
    raise SystemExit(main())
