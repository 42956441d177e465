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
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[1]
VIDEOS = ["pant_1/move1", "pant_2/move1", "pant_2/move2", "towel_1/move1", "towel_2/move1", "towel_2/move2"]
TINY = {"segment": {"size": 64}, "ablation": {"backbones": "alexnet", "modalities": "depth", "head": "16", "epochs": 2, "batch_size": 16},
        "lstm": {"epochs": 2, "batch_size": 8}, "continuous": {"n_boot": 100}}


def run(cmd, cwd, check=True):
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}"}
    r = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True)
    if check and r.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed:\n{r.stdout[-2000:]}\n{r.stderr[-2000:]}")
    return r


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp) / "repo"
        work.mkdir()
        for item in ("dvc.yaml", "notebooks", "cpdyn"):
            src = REPO / item
            shutil.copytree(src, work / item, ignore=shutil.ignore_patterns("__pycache__")) if src.is_dir() else shutil.copy(src, work / item)
        cap = work / "captures"
        cap.mkdir()
        for name in ("session.json", "catalogue.csv"):
            shutil.copy(REPO / "data/captures" / name, cap / name)
        for v in VIDEOS:
            shutil.copytree(REPO / "data/captures" / v, cap / v)
        params = yaml.safe_load((REPO / "params.yaml").read_text())
        params["import"]["source"] = "captures"
        for section, values in TINY.items():
            params[section].update(values)
        (work / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
        for cmd in (["git", "init", "-q"], ["dvc", "init", "-q"], ["dvc", "config", "core.analytics", "false"]):
            run(cmd, work)
        t0 = time.perf_counter()
        run(["dvc", "repro"], work)
        base = time.perf_counter() - t0
        run(["git", "add", "-A"], work)
        run(["git", "-c", "user.name=bench", "-c", "user.email=bench@localhost", "commit", "-qm", "tiny baseline"], work)
        for backbone in ("resnet18", "vgg16"):
            run(["dvc", "exp", "run", "--queue", "-n", f"tiny-{backbone}", "-S", f"ablation.backbones={backbone}", "-S", f"ablation.select_backbone={backbone}"], work)
        t0 = time.perf_counter()
        run(["dvc", "queue", "start", "-j", str(args.jobs)], work)
        while True:
            status = run(["dvc", "queue", "status"], work).stdout
            if "Queued" not in status and "Running" not in status:
                break
            time.sleep(2)
        queued = time.perf_counter() - t0
        print(status.strip())
        shown = run(["dvc", "exp", "show", "--no-pager", "--md", "--drop", "^(?!Experiment|ablation.backbones|shape.continuous_acc|weight.continuous_acc|grid.*class_avg).*$"], work, check=False)
        print(shown.stdout or shown.stderr)
        print(f"baseline dvc repro (tiny profile, 6 videos): {base:.1f} s")
        print(f"2 queued experiments with dvc queue start -j {args.jobs}: {queued:.1f} s wall")
        if "Failed" in status:
            raise SystemExit("a queued experiment failed")


if __name__ == "__main__":
    main()
