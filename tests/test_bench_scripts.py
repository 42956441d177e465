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
