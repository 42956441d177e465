"""Step 4 on one fold, its models one by one against the same models as stacks: time and agreement.

    python benchmarks/bench_stacked.py [--fold 1] [--lstm-only]

Both train every model of ``lstm:`` (``params.yaml``: the paper's LSTM and ``lstm.models``, every task and
training seed) on the fold's frozen extractor and feature cache, on one thread as step 4 does
(``dynamics.THREADS``), without checkpoints: "one by one" is ``dynamics._train_one_by_one`` (each model alone,
the LSTM through its fused C cell, the GRU through ``nn.GRU``), "stacked" is ``dynamics._train_stacks`` (the
step-4 default: the LSTMs of every task and seed as one stack, each other model's seeds as one per task). The
script prints both wall times, their ratio, and how far the two disagree: the largest difference of any
history column (validation accuracy and loss per epoch) and of any trained weight, and whether every model
kept the same epoch. ``--lstm-only``: the paper's LSTMs alone (every task and seed), one by one
(``train_lstm``) against their stack (``train_lstm_stack``), after one epoch of warm-up (torch's first optimiser
step imports its compiler, about 2 s). It needs the default pipeline's steps 1-3 (``build/``: ``dvc repro
ablation``).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch

REPO = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--fold", type=int, default=1)
    parser.add_argument("--lstm-only", action="store_true", help="the paper's LSTMs only, one by one and stacked")
    args = parser.parse_args()
    from cpdyn import config
    from cpdyn import stage_files as files
    from cpdyn.dynamics import train as dy
    from cpdyn.dynamics.feature_cache import cache_features, extractor_videos, freeze, load_extractors

    torch.set_num_threads(dy.THREADS)
    cfg = config.load("lstm", REPO / "params.yaml")
    ablation_dir = files.fold_dir(REPO / "build/ablation", args.fold)
    extractors = load_extractors(ablation_dir)
    nets, data, caches, params = {}, {}, {}, {}
    for task, (net, _) in extractors.items():
        freeze(net)
        videos = extractor_videos(
            net, REPO / "build/import/videos.csv", REPO / "build/segment", ablation_dir / files.SPLIT
        )
        nets[task], data[task] = net, videos
        caches[task] = {s: cache_features(net, videos.subset(s), cfg.precision, False) for s in ("train", "val")}
        params[task] = {}
    if args.lstm_only:
        return lstm_only(args.fold, cfg, nets, data, caches)
    results, seconds = {}, {}
    for name, train in (("one by one", dy._train_one_by_one), ("stacked", dy._train_stacks)):
        start = time.perf_counter()
        results[name] = train(nets, data, caches, params, cfg, None, False)
        seconds[name] = time.perf_counter() - start
    alone, stacked = results["one by one"], results["stacked"]
    history_gap, weight_gap, same_epochs, models = 0.0, 0.0, True, 0
    for task, by_seed in alone.items():
        for seed, a in by_seed.items():
            b = stacked[task][seed]
            pairs = [(a.lstm, a.history, None, b.lstm, b.history, None)]
            pairs += [
                (m.model, m.history, m.epoch, b.models[k].model, b.models[k].history, b.models[k].epoch)
                for k, m in a.models.items()
            ]
            for ma, ha, ea, mb, hb, eb in pairs:
                models += 1
                cols = [c for c in ha.columns if c.startswith(("val_", "train_"))]
                history_gap = max(history_gap, float(np.max(np.abs(ha[cols].to_numpy() - hb[cols].to_numpy()))))
                for x, y in zip(ma.state_dict().values(), mb.state_dict().values(), strict=True):
                    weight_gap = max(weight_gap, float((x - y).abs().max()))
                same_epochs &= ea == eb
    print(f"fold {args.fold}: {models} models ({', '.join(cfg.model_list())}; {len(alone)} tasks x {cfg.seeds} seeds)")
    print("| scheme | wall (s) |")
    print("| --- | --- |")
    for name, s in seconds.items():
        print(f"| {name} | {s:.1f} |")
    print(f"speed-up: {seconds['one by one'] / seconds['stacked']:.1f}x")
    print(f"largest difference: history {history_gap:.2e}, weights {weight_gap:.2e}; same kept epochs: {same_epochs}")


def lstm_only(fold: int, cfg, nets, data, caches) -> None:
    """The paper's LSTMs of every task and seed one by one and as their stack: wall times and whether they agree."""
    import dataclasses

    from cpdyn.dynamics import train as dy

    task = next(iter(nets))
    warm = dataclasses.replace(cfg, epochs=1)
    dy.train_lstm(nets[task], task, *(data[task].subset(s) for s in ("train", "val")), warm, progress=False,
                  train_cache=caches[task]["train"], val_cache=caches[task]["val"])  # fmt: skip
    tasks = tuple(nets)
    net = nets[task]
    if any(nets[t] is not net for t in tasks):
        raise SystemExit("--lstm-only needs one extractor for every task (a joint network)")
    train, val = data[task].subset("train"), data[task].subset("val")
    start = time.perf_counter()
    alone = {
        (t, seed): dy.train_lstm(net, t, train, val, dataclasses.replace(cfg, seed=seed), progress=False,
                                 train_cache=caches[t]["train"], val_cache=caches[t]["val"])
        for t in tasks for seed in cfg.seed_list()
    }  # fmt: skip
    one_by_one = time.perf_counter() - start
    start = time.perf_counter()
    stacked = dy.train_lstm_stack(
        net, tasks, train, val, cfg, caches[task]["train"], caches[task]["val"], progress=False
    )
    stack = time.perf_counter() - start
    same = all(
        a[1].equals(stacked[k][1])
        and all(torch.equal(x, y) for x, y in zip(a[0].state_dict().values(), stacked[k][0].state_dict().values()))
        for k, a in alone.items()
    )
    print(f"fold {fold}: the paper's LSTM, {len(tasks)} tasks x {cfg.seeds} seeds, {cfg.epochs} epochs")
    print("| scheme | wall (s) |")
    print("| --- | --- |")
    print(f"| one by one | {one_by_one:.1f} |")
    print(f"| stacked | {stack:.1f} |")
    print(f"speed-up: {one_by_one / stack:.2f}x; histories and weights bit-identical: {same}")


if __name__ == "__main__":
    main()
