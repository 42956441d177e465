"""The ablation grid in parallel through DVC's experiment queue, on a tiny profile.

    python benchmarks/bench_queue.py [--jobs 2]

In a temporary clone with a 6-video subset of the sample and a tiny profile: one baseline
``dvc repro``, then two queued experiments (one per backbone) run by ``dvc queue start -j N``,
and ``dvc exp show``. Prints the wall times and the experiments table. On a machine with
several GPUs, each queue worker trains one experiment (CUDA_VISIBLE_DEVICES per worker is up to
the user; see the README).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from tests.tiny_project import make_tiny_project  # noqa: E402
from tests.tiny_project import run as _run  # noqa: E402


def run(cmd, cwd, check=True):
    r = _run(cmd, cwd)
    if check and r.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed:\n{r.stdout[-2000:]}\n{r.stderr[-2000:]}")
    return r


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        work = make_tiny_project(Path(tmp) / "repo", {"segment": {"input_px": 64}})
        t0 = time.perf_counter()
        run(["dvc", "repro"], work)
        base = time.perf_counter() - t0
        run(["git", "add", "-A"], work)
        run(
            ["git", "-c", "user.name=bench", "-c", "user.email=bench@localhost", "commit", "-qm", "tiny baseline"], work
        )
        for backbone in ("resnet18", "vgg16"):
            run(
                [
                    "dvc",
                    "exp",
                    "run",
                    "--queue",
                    "-n",
                    f"tiny-{backbone}",
                    "-S",
                    f"ablation.backbones={backbone}",
                    "-S",
                    f"ablation.select={backbone}-depth",
                ],
                work,
            )
        t0 = time.perf_counter()
        run(["dvc", "queue", "start", "-j", str(args.jobs)], work)
        while True:
            status = run(["dvc", "queue", "status"], work).stdout
            if "Queued" not in status and "Running" not in status:
                break
            time.sleep(2)
        queued = time.perf_counter() - t0
        print(status.strip())
        shown = run(
            [
                "dvc",
                "exp",
                "show",
                "--no-pager",
                "--md",
                "--drop",
                "^(?!Experiment|ablation.backbones|shape.continuous_acc|weight.continuous_acc|grid.*class_avg).*$",
            ],
            work,
            check=False,
        )
        print(shown.stdout or shown.stderr)
        print(f"baseline dvc repro (tiny profile, 6 videos): {base:.1f} s")
        print(f"2 queued experiments with dvc queue start -j {args.jobs}: {queued:.1f} s wall")
        if "Failed" in status:
            raise SystemExit("a queued experiment failed")


if __name__ == "__main__":
    main()
