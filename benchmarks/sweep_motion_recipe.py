"""The recipe of step 4's models, chosen on the validation garments (whole training garments held out).

    python benchmarks/sweep_motion_recipe.py [--build build] [--epochs 30] [--batch 8,32] [--lstm-batch 32,128]

Reads a finished pipeline's step 3 (fold 1's extractor and split) from ``--build``, caches the frozen
extractor's features of the training and validation videos (never the test garments'), trains the sequence
and motion models with each hidden width, learning rate and batch (videos per step), and the paper's LSTM
with each ``--lstm-batch`` (windows per step, its learning rate scaled with the batch from ``lstm.lr``), and
prints the best validation frame (window) accuracy per task and its mean, with the seconds each took.
``params.yaml`` ``lstm:`` holds the chosen rows.
"""

from __future__ import annotations

import argparse
import itertools
import time
from pathlib import Path

from cpdyn import config
from cpdyn import stage_files as files
from cpdyn.dynamics import feature_cache as fc
from cpdyn.dynamics import train as dy
from cpdyn.dynamics.motion import train_motion_model


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--build", default="build")
    parser.add_argument("--params", default="params.yaml")
    parser.add_argument("--epochs", type=int, default=30)
    parser.add_argument("--hidden", default="32,64,128")
    parser.add_argument("--lr", default="0.001,0.003")
    parser.add_argument("--batch", default="8,32", help="videos per step of the sequence and motion models")
    parser.add_argument("--lstm-batch", default="32,128", help="windows per step of the paper's LSTM")
    args = parser.parse_args()
    cfg = config.load("lstm", args.params)
    build = Path(args.build)
    features, labels = {}, {}
    fold1 = build / "ablation" / "fold1"
    extractors = fc.load_extractors(fold1)
    for task, (net, _) in extractors.items():
        fc.freeze(net)
        data = fc.extractor_videos(net, build / "import" / files.VIDEOS, build / "segment", fold1 / files.SPLIT)
        cache = {s: fc.cache_features(net, data.subset(s), cfg.precision, progress=False) for s in ("train", "val")}
        for split, (feats, labs) in dy.motion_inputs(data, cache, task).items():
            features[task, split], labels[task, split] = feats, labs
    tasks = sorted({t for t, _ in features})
    n_train, n_val = len(features[tasks[0], "train"]), len(features[tasks[0], "val"])
    print(f"Recipe sweep on the validation drops ({n_train} training, {n_val} validation videos; {args.epochs} epochs)")
    lstm_rows(cfg, extractors, build, fold1, [int(b) for b in args.lstm_batch.split(",")])
    print(
        "| model | hidden | lr | batch | " + " | ".join(f"val {t} (frame acc)" for t in tasks) + " | mean | seconds |"
    )
    print("| --- | --- | --- | --- | " + " | ".join("---" for _ in tasks) + " | --- | --- |")
    for kind, hidden, lr, batch in itertools.product(
        ("sequence", "motion"),
        [int(h) for h in args.hidden.split(",")],
        [float(x) for x in args.lr.split(",")],
        [int(b) for b in args.batch.split(",")],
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
                batch_size=batch,
                seed=cfg.seed,
                progress=False,
            )
            accs.append(float(history.set_index("epoch").loc[epoch, "val_acc"]))
        cells = " | ".join(f"{100 * a:.1f}" for a in accs)
        mean = 100 * sum(accs) / len(accs)
        print(
            f"| {kind} | {hidden} | {lr:g} | {batch} | {cells} | {mean:.1f} | {time.perf_counter() - t0:.1f} |",
            flush=True,
        )


def lstm_rows(cfg, extractors, build: Path, fold1: Path, batches: list[int]) -> None:
    """The paper's LSTM at each batch (windows per step), its learning rate scaled with the batch: the last
    epoch's validation window accuracy per task, as step 4 reports it."""
    import dataclasses

    print("| paper's LSTM: batch | lr | " + " | ".join(f"val {t} (window acc)" for t in extractors) + " | seconds |")
    print("| --- | --- | " + " | ".join("---" for _ in extractors) + " | --- |")
    for batch in batches:
        run = dataclasses.replace(cfg, batch_size=batch, lr=cfg.lr * batch / cfg.batch_size)
        t0, accs = time.perf_counter(), []
        for task, (net, _) in extractors.items():
            data = fc.extractor_videos(net, build / "import" / files.VIDEOS, build / "segment", fold1 / files.SPLIT)
            _, history = dy.train_lstm(net, task, data.subset("train"), data.subset("val"), run, progress=False)
            accs.append(float(history.iloc[-1]["val_acc"]))
        cells = " | ".join(f"{100 * a:.1f}" for a in accs)
        print(f"| {batch} | {run.lr:g} | {cells} | {time.perf_counter() - t0:.1f} |", flush=True)


if __name__ == "__main__":
    main()
