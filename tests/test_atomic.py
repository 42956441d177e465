"""cpdyn.atomic: a folder output replaces its predecessor whole, or not at all, even with two writers at once."""

import multiprocessing as mp

import pytest

from cpdyn.atomic import atomic_dir
from cpdyn.errors import FilesystemError


def _write(path, name, n_files):
    with atomic_dir(path) as tmp:
        for i in range(n_files):
            (tmp / f"{i}.txt").write_text(name)


def test_a_folder_replaces_the_folder_there_and_a_failed_block_keeps_it(tmp_path):
    out = tmp_path / "out"
    out.write_text("a file where the folder goes")
    with pytest.raises(FilesystemError, match="out is a file, where cpdyn writes a folder"):
        _write(out, "first", 3)
    assert out.read_text() == "a file where the folder goes"
    out.unlink()
    _write(out, "first", 3)
    assert sorted(p.name for p in out.iterdir()) == ["0.txt", "1.txt", "2.txt"]
    _write(out, "second", 2)
    assert {p.name: p.read_text() for p in out.iterdir()} == {"0.txt": "second", "1.txt": "second"}
    with pytest.raises(RuntimeError, match="killed"), atomic_dir(out) as tmp:
        (tmp / "half.txt").write_text("half")
        raise RuntimeError("killed")
    assert {p.name: p.read_text() for p in out.iterdir()} == {"0.txt": "second", "1.txt": "second"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]  # no temporary or set-aside folder left


def _race(path, barrier, rank, rounds, errors):
    try:
        for r in range(rounds):
            barrier.wait()
            _write(path, f"{rank}-{r}", 4)
    except Exception as err:  # noqa: BLE001 - the test reports every writer's failure
        errors.put(f"writer {rank}, round {r}: {err!r}")
        barrier.abort()


def test_writers_of_one_folder_at_once_all_succeed_and_one_whole_folder_is_left(tmp_path):
    out = tmp_path / "out"
    ctx = mp.get_context("fork")
    n, rounds = 6, 40
    barrier, errors = ctx.Barrier(n), ctx.Queue()
    procs = [ctx.Process(target=_race, args=(out, barrier, rank, rounds, errors)) for rank in range(n)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(120)
    failures = [errors.get() for _ in range(errors.qsize())] if not errors.empty() else []
    assert not failures, failures
    assert all(p.exitcode == 0 for p in procs)
    contents = {f.name: f.read_text() for f in out.iterdir()}
    assert sorted(contents) == ["0.txt", "1.txt", "2.txt", "3.txt"]
    assert len(set(contents.values())) == 1  # one writer's folder, whole
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]
