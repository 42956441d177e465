"""The recipe of step 4's sequence and motion models, chosen on the validation drops of the training garments.

    python benchmarks/sweep_motion_recipe.py [--build build] [--epochs 30]

Reads a finished pipeline's step 3 (the selected extractor and its split) from ``--build``, caches the frozen
extractor's features of the training and validation videos (never the test garments'), trains each model
with each hidden width and learning rate, and prints the best validation frame accuracy per task and its
mean, with the seconds each took. ``params.yaml`` ``lstm.sequence_*`` holds the chosen row.
"""

from __future__ import annotations

import argparse
import itertools
import time
from pathlib import Path

from cpdyn import config
from cpdyn import dynamics as dy
from cpdyn import stage_files as files
from cpdyn.motion import train_motion_model


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--build", default="build")
    parser.add_argument("--params", default="params.yaml")
    parser.add_argument("--epochs", type=int, default=30)
    parser.add_argument("--hidden", default="32,64,128")
    parser.add_argument("--lr", default="0.001,0.003")
    args = parser.parse_args()
    cfg = config.load("lstm", args.params)
    build = Path(args.build)
    features, labels = {}, {}
    for task, (net, _) in dy.load_extractors(build / "ablation").items():
        dy.freeze(net)
        data = dy.extractor_videos(
            net, build / "import" / files.VIDEOS, build / "segment", build / "ablation" / files.SPLIT
        )
        cache = {s: dy.cache_features(net, data.subset(s), cfg.precision, progress=False) for s in ("train", "val")}
        for split, (feats, labs) in dy.motion_inputs(data, cache, task).items():
            features[task, split], labels[task, split] = feats, labs
    tasks = sorted({t for t, _ in features})
    n_train, n_val = len(features[tasks[0], "train"]), len(features[tasks[0], "val"])
    print(f"Recipe sweep on the validation drops ({n_train} training, {n_val} validation videos; {args.epochs} epochs)")
    print("| model | hidden | lr | " + " | ".join(f"val {t} (frame acc)" for t in tasks) + " | mean | seconds |")
    print("| --- | --- | --- | " + " | ".join("---" for _ in tasks) + " | --- | --- |")
    for kind, hidden, lr in itertools.product(
        ("sequence", "motion"), [int(h) for h in args.hidden.split(",")], [float(x) for x in args.lr.split(",")]
    ):
        t0, accs = time.perf_counter(), []
        for task in tasks:
            _, history, epoch = train_motion_model(
                kind,
                task,
                (features[task, "train"], labels[task, "train"]),
                (features[task, "val"], labels[task, "val"]),
                hidden=hidden,
                epochs=args.epochs,
                lr=lr,
                batch_size=cfg.sequence_batch_size,
                seed=cfg.seed,
                progress=False,
            )
            accs.append(float(history.set_index("epoch").loc[epoch, "val_acc"]))
        cells = " | ".join(f"{100 * a:.1f}" for a in accs)
        mean = 100 * sum(accs) / len(accs)
        print(f"| {kind} | {hidden} | {lr:g} | {cells} | {mean:.1f} | {time.perf_counter() - t0:.1f} |", flush=True)


if __name__ == "__main__":
    main()
