"""The benchmark scripts' own measurements, on inputs whose answer is known."""

import importlib.util

import cv2
import numpy as np

from tests.conftest import REPO


def _load(name: str):
    spec = importlib.util.spec_from_file_location(name, REPO / "benchmarks" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_sample_relief_reads_a_raised_patch_against_a_tilted_floor(tmp_path, capsys, monkeypatch):
    relief = _load("bench_sample_relief")
    drop = tmp_path / "captures" / "towel_1" / "move1"
    (drop / "depth").mkdir(parents=True)
    (drop / "mask").mkdir()
    r, c = np.indices((120, 160))
    floor = 1.0 / (1 / 1500 + 2e-7 * r - 1e-7 * c)  # a tilted floor: inverse depth linear in the pixel
    garment = (r >= 50) & (r < 70) & (c >= 60) & (c < 100)
    depth = np.where(garment, floor - 30.0, floor)  # a patch 30 mm nearer than the floor
    cv2.imwrite(str(drop / "depth" / "001.png"), np.full((120, 160), 900, np.uint16))  # not the last frame
    cv2.imwrite(str(drop / "depth" / "002.png"), np.round(depth).astype(np.uint16))
    cv2.imwrite(str(drop / "mask" / "002.png"), garment.astype(np.uint8) * 255)
    stats = relief.last_frame_relief(drop)
    assert abs(stats["floor_p5"]) < 1.0 and abs(stats["floor_p95"]) < 1.0  # only the mm rounding
    assert abs(stats["garment_p50"] - 30.0) < 1.0 and abs(stats["garment_p95"] - 30.0) < 1.0
    assert stats["garment_levels"] > 1  # the tilt spreads the patch over several depth values
    monkeypatch.setattr("sys.argv", ["bench_sample_relief.py", str(tmp_path / "captures")])
    relief.main()
    row = [line for line in capsys.readouterr().out.splitlines() if "| towel |" in line]
    assert len(row) == 1 and "| towel | 1 |" in row[0] and "| 30.0 / 30." in row[0]


def test_cell_threads_trains_the_recipe_deterministically_at_a_fixed_thread_count():
    import torch

    threads = _load("bench_cell_threads")
    before = torch.get_num_threads()
    try:
        first = threads.train_cell("alexnet", "depth", 1, 1, str(REPO / "params.yaml"))
        again = threads.train_cell("alexnet", "depth", 1, 1, str(REPO / "params.yaml"))
    finally:
        torch.set_num_threads(before)
    assert first["weights"] == again["weights"]  # the same weights after the same epoch
    assert first["weights"] != first["initial"] == again["initial"]  # which moved them from the same start
    other = threads.train_cell("alexnet", "rgb", 1, 1, str(REPO / "params.yaml"))
    torch.set_num_threads(before)
    assert other["weights"] != first["weights"]  # the hash reads the weights


def test_frame_store_bench_holds_a_quarter_of_the_float_copys_memory_for_the_same_floats(tmp_path):
    import torch

    store = _load("bench_frame_store")
    store.write_data_set(tmp_path, side=96, frames=800)  # 4 drops: 800 RGB frames, 22 MB uint8, 88 MB float32
    before = torch.get_num_threads()
    try:
        rows = {way: store.child(way, tmp_path, 800, "rgb") for way in ("float", "store")}
    finally:
        torch.set_num_threads(before)
    assert rows["float"]["checksum"] == rows["store"]["checksum"]  # the same batches, to the bit
    # the float copy holds every frame as float32 twice (concatenated, then channels-last): >= 2 x 88 MB
    assert rows["float"]["peak_anon_gb"] >= 0.15 and rows["store"]["peak_anon_gb"] <= 0.05


def _run_reports(*, acc: float, leader: str, verdict: str, reads_order: list[str]) -> dict:
    """A hand-built run's reports: one grid cell per backbone, one task, one step-4 model."""
    cell = lambda v: {  # noqa: E731
        "class_avg_acc": v,
        "class_avg_ci95": [v - 0.1, v + 0.1],
        "class_avg_acc_sd": 0.02,
        "ensemble_class_avg_acc": v,
        "ensemble_ci95": [v - 0.05, v + 0.05],
        "seeds": [42, 43],
        "class_avg_acc_by_seed": [v - 0.01, v + 0.01],
    }
    return {
        "grid": {
            "grid": {"alexnet-depth": {"shape": cell(acc)}, "vgg16-depth": {"shape": cell(0.3)}},
            "decided": {
                "shape": {
                    "leader": leader,
                    "leader_vs_others": [{"a": "alexnet-depth", "b": "vgg16-depth", "verdict": verdict}],
                    "depth_vs_rgb": [],
                }
            },
            "selected": "alexnet-depth",
        },
        "ablation": {"shape_test_class_avg_acc": 0.4},
        "continuous": {"shape": {"frame_ma_acc": 0.5, "frame_ma_ci95": [0.4, 0.6]}},
        "dynamics": {
            "shape": {
                "sequence": {
                    "continuous_acc": 0.55,
                    "continuous_ci95": [0.5, 0.6],
                    "seeds": {"continuous_acc_std": 0.0},
                }
            }
        },
        "verdicts": {
            "motion": {"shape": {"control": "frame", "beats_frame_ma": [], "reads_order": reads_order, "tells": False}},
            "targets": [{"target": "shape", "met": False}],
        },
    }


def test_compare_runs_flags_a_figure_outside_its_interval_and_tells_kinds_of_moved_claims_apart():
    compare = _load("compare_runs")
    committed = _run_reports(acc=0.4, leader="alexnet-depth", verdict="alexnet-depth", reads_order=[])
    # alexnet moves 0.15 (out of its +-0.1 interval, 7.5 seed sds); the other run's paired test says vgg16 wins
    moved = _run_reports(acc=0.25, leader="vgg16-depth", verdict="vgg16-depth", reads_order=["sequence"])
    rows, said = compare.compare(committed, moved)
    by_name = {r["figure"]: r for r in rows}
    mean = by_name["grid alexnet-depth shape: seed mean"]
    assert mean["inside"] is False and abs(mean["difference"] + 0.15) < 1e-12 and abs(mean["in_sd"] - 7.5) < 1e-9
    assert by_name["grid vgg16-depth shape: seed mean"]["inside"] is True  # unchanged
    assert by_name["step 5 shape: GRU, seed mean"]["in_sd"] is None  # no spread over seeds: no ratio
    assert by_name["single frame shape"]["inside"] is None  # a figure without an interval is not judged
    change = {c["claim"]: c["change"] for c in said}
    assert change["grid shape: alexnet-depth against vgg16-depth"] == "reversed"
    assert change["grid shape: highest seed mean"] == "another choice"
    assert change["step 5 shape: the GRU reads the frames' order"] == "one run only"
    assert change["extractor chosen"] == change["target shape met"] == "same"
    tie = _run_reports(acc=0.4, leader="alexnet-depth", verdict="tie", reads_order=[])
    _, said = compare.compare(committed, tie)
    assert {c["claim"]: c["change"] for c in said}["grid shape: alexnet-depth against vgg16-depth"] == "one run only"
    text = compare.markdown(*compare.compare(committed, moved), ("a", "b"))
    assert "outside: grid alexnet-depth shape: seed mean, grid alexnet-depth shape: seed ensemble" in text
    assert "1 reversed" in text and "this run tests 1, and 0 of them hold in it" in text


def test_the_benchmarks_comparison_across_cpus_is_what_the_committed_metrics_give():
    """docs/benchmarks.md's comparison of the committed run with the AVX-512 run kept in benchmarks/runs: a rerun
    that changes the committed metrics fails here until the other machine's run is made again, or the section
    goes."""
    compare = _load("compare_runs")
    rows, said = compare.compare(
        compare.read_reports(str(REPO / "reports")), compare.read_reports(str(REPO / "benchmarks/runs/epyc-avx512"))
    )
    text = compare.markdown(rows, said, ("EPYC, AVX2 (committed)", "EPYC, AVX-512"), only_moved=True)
    assert text in (REPO / "docs/benchmarks.md").read_text()


def test_extractor_seeds_spread_tells_the_extractors_share_from_step_4s():
    bench = _load("bench_extractor_seeds")
    # rows: extractor seeds, columns: step 4's seeds; the extractor moves a row by 10, step 4's seeds by 2
    acc = np.array([[10.0, 12.0, 14.0], [20.0, 22.0, 24.0], [30.0, 32.0, 34.0]])
    s = bench.spread(acc)
    assert (s["mean"], s["first_extractor_mean"], s["first_extractor_sd"]) == (22.0, 12.0, 2.0)
    assert (s["step4_seed_sd"], s["extractor_means_sd"]) == (2.0, 10.0)
    assert s["extractor_sd"] == round(float(np.sqrt(100 - 4 / 3)), 2)  # less the third of step 4's variance
    assert (s["matched_mean"], s["matched_sd"]) == (22.0, 12.0)  # the diagonal: 10, 22, 34
    # the same rows for every extractor: the extractor's share is nil, however noisy step 4's seeds are
    same = bench.spread(np.array([[10.0, 20.0, 30.0]] * 3))
    assert same["extractor_means_sd"] == same["extractor_sd"] == 0.0 and same["step4_seed_sd"] == 10.0
    # rows' means differing by less than step 4's noise allows: the extractor's share is estimated at zero
    assert bench.spread(np.array([[10.0, 20.0, 30.0], [11.0, 21.0, 31.0]]))["extractor_sd"] == 0.0
    assert np.isnan(bench.spread(np.ones((2, 3)))["matched_mean"])  # 2 extractors, 3 seeds: no matched pairs


def test_docs_table_of_the_extractors_seeds_is_what_the_kept_result_gives():
    """docs/study.md's table of the extractor's seeds against step 4's: what the script prints from the result kept
    in benchmarks/runs (with that run's step 5 intervals), so a rerun that changes either fails here."""
    bench = _load("bench_extractor_seeds")
    run = REPO / "benchmarks/runs/epyc-avx512"
    lines = bench.table(bench.load_result(run / "extractor_seeds.json"), *bench.run_reports(run))
    assert len(lines) == 2 + 2 * (1 + 4 * 3)  # per task the frames' MA and three figures of each of 4 models
    assert "\n".join(f"  {line}" for line in lines) in (REPO / "docs/study.md").read_text()


def test_interval_coverage_simulates_cells_of_known_truth_and_scores_the_grids_interval():
    bench = _load("bench_interval_coverage")
    rng = np.random.default_rng(0)
    means = bench.SHAPE_MEANS
    counts = bench.simulate_counts(rng, means, garments=2, seeds=3, garment_sd=1.0, seed_sd=0.3, frames=100)
    assert counts.shape == (3, 2 * len(means), len(means), len(means))
    assert (counts.sum(axis=(2, 3)) == 100).all()  # every garment's test frames, per seed
    for g in range(counts.shape[1]):  # garment g is of shape g // 2: its frames are counted in that row only
        assert counts[:, g].sum(axis=2)[:, g // 2].tolist() == [100, 100, 100]
    # without garment or seed noise the truth is the shapes' mean accuracy, and the frames' noise alone stays
    # inside the interval about as often as it says
    assert abs(bench.truth(rng, means, 0.0, 0.0, draws=10) - float(np.mean(means))) < 1e-12
    quiet = bench.coverage(rng, reps=60, boot=300, garments=4, seeds=3, garment_sd=0.0, seed_sd=0.0)
    assert quiet["coverage"] >= 0.85 and 0 < quiet["width"] < 15
    # garments that differ a lot within a shape, one of each: the interval's width does not follow them
    wide = bench.coverage(rng, reps=60, boot=300, garments=1, seeds=3, garment_sd=3.0, seed_sd=0.0)
    assert wide["coverage"] < quiet["coverage"] and wide["corrected"] > wide["coverage"]
    # the candidate fix: widened about the estimate by t(4) / z * sqrt(5 / 4) for 5 garments
    from cpdyn.metrics import small_sample_interval

    low, high = small_sample_interval((0.4, 0.7), 0.5, clusters=5)
    factor = 2.7764451 / 1.9599640 * np.sqrt(5 / 4)
    assert abs(low - (0.5 - 0.1 * factor)) < 1e-6 and abs(high - (0.5 + 0.2 * factor)) < 1e-6
