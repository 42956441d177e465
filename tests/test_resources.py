"""Faults of resources and interrupts: a full disk, a corrupted sample, Ctrl-C, too little memory for torch. Each
is one named error, with a non-zero exit, and nothing half-written is kept."""

import errno
import json
import os
import resource
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import nbformat
import numpy as np
import pytest
import torch

from cpdyn.atomic import atomic_dir, write_json
from cpdyn.checkpoints import save_checkpoint
from cpdyn.errors import DiskFullError
from tests.tiny_project import REPO, run

TORCH_FULL = "[enforce fail at inline_container.cc:672] . unexpected pos 1962176 vs 1962064"  # torch.save's words


def _no_leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


def test_a_full_disk_met_by_any_writer_is_one_named_error(tmp_path, monkeypatch):
    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(Path, "write_text", full)
    with pytest.raises(DiskFullError, match=rf"{tmp_path / 'm.json'}: no space left on the device \(\d+ bytes free"):
        write_json(tmp_path / "m.json", {"a": 1})
    monkeypatch.undo()
    assert not (tmp_path / "m.json").exists() and _no_leftovers(tmp_path) == []

    # torch.save signals a full disk with a RuntimeError from its zip writer, not an OSError
    def torch_full(obj, f, *args, **kwargs):
        Path(f).write_bytes(b"PK\x03\x04 half a checkpoint")
        raise RuntimeError(TORCH_FULL)

    monkeypatch.setattr(torch, "save", torch_full)
    with pytest.raises(DiskFullError, match="c.pt: no space left on the device.*free some space") as caught:
        save_checkpoint(tmp_path / "c.pt", epoch=1)
    assert caught.value.__cause__ is None and caught.value.__suppress_context__  # no chained traceback
    assert not (tmp_path / "c.pt").exists() and _no_leftovers(tmp_path) == []

    # a folder written whole (segmentation, synth): np.savez inside it meets the full disk
    monkeypatch.setattr(np, "savez", lambda *a, **k: full())
    with pytest.raises(DiskFullError, match="segment: no space left"):
        with atomic_dir(tmp_path / "segment") as tmp:
            np.savez(tmp / "v.npz", x=np.zeros(3))
    assert not (tmp_path / "segment").exists() and _no_leftovers(tmp_path) == []

    # a RuntimeError that is not about writing stays a bug, and an OSError of another kind stays itself
    monkeypatch.setattr(torch, "save", lambda *a, **k: (_ for _ in ()).throw(RuntimeError("shape mismatch")))
    with pytest.raises(RuntimeError, match="shape mismatch"):
        save_checkpoint(tmp_path / "c.pt", epoch=1)


@pytest.fixture
def small_disk(tmp_path):
    """A real 2 MB file system (tmpfs), where this machine lets the tests mount one; skipped elsewhere."""
    mount = tmp_path / "small"
    mount.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(mount)], capture_output=True)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({done.stderr.decode().strip()})")
    try:
        yield mount
    finally:
        subprocess.run(["umount", str(mount)], capture_output=True)


def test_on_a_real_full_disk_a_checkpoint_and_a_notebook_stage_end_in_one_line(small_disk, tmp_path):
    big = {"model": torch.zeros(700_000)}  # 2.8 MB: more than the file system holds
    with pytest.raises(DiskFullError, match=rf"{small_disk / 'c.pt'}: no space left on the device \(\d+ bytes free"):
        save_checkpoint(small_disk / "c.pt", **big)
    assert list(small_disk.iterdir()) == []  # nothing half-written
    save_checkpoint(small_disk / "c.pt", model=torch.zeros(1000))  # with room, the same write succeeds
    (small_disk / "c.pt").unlink()

    # a stage notebook that meets it: one DiskFullError line, exit 2, no traceback
    nb = nbformat.v4.new_notebook()
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    nb.cells = [
        nbformat.v4.new_code_cell("from cpdyn.errors import show_errors_plainly\nshow_errors_plainly()"),
        nbformat.v4.new_code_cell(
            f"import torch\nfrom cpdyn.checkpoints import save_checkpoint\n"
            f"save_checkpoint({str(small_disk / 'c.pt')!r}, model=torch.zeros(700_000))"
        ),
    ]
    nbformat.write(nb, tmp_path / "in.ipynb")
    done = run([sys.executable, "-m", "cpdyn.notebook_run", "-k", "python3", "in.ipynb", "out.ipynb"], tmp_path)
    lines = [ln for ln in done.stderr.splitlines() if ln.strip()]
    assert done.returncode == 2, done.stderr[-2000:]
    assert lines[-1].startswith(f"DiskFullError: {small_disk / 'c.pt'}: no space left on the device (")
    assert "Traceback" not in done.stderr and "This is a bug" not in done.stderr
    assert list(small_disk.iterdir()) == []


def _git_dvc_project(root: Path) -> Path:
    """A git + DVC project with a folder of three files tracked by data.dvc, pushed to a local remote configured
    as cpdyn's sample remote is (its ``verify`` setting read from the repository's .dvc/config)."""
    import configparser

    dvc = [sys.executable, "-m", "dvc"]
    project = root / "project"
    (project / "data").mkdir(parents=True)
    for i in range(3):
        (project / "data" / f"f{i}.txt").write_text(f"garment {i}\n")
    config = configparser.ConfigParser()
    config.read(REPO / ".dvc" / "config")
    verify = config["'remote \"sample\"'"].get("verify", "false")
    for cmd in (
        ["git", "init", "-q"],
        [*dvc, "init", "-q"],
        [*dvc, "add", "-q", "data"],
        [*dvc, "remote", "add", "-d", "sample", "../remote"],
        [*dvc, "remote", "modify", "sample", "verify", verify],
        [*dvc, "push", "-q"],
    ):
        done = subprocess.run(cmd, cwd=project, capture_output=True, text=True, timeout=120)
        assert done.returncode == 0, (cmd, done.stderr)
    return project


def _corrupt(path: Path) -> None:
    """Flip 4 bytes of ``path`` (a DVC object: read-only)."""
    os.chmod(path, 0o644)
    data = bytearray(path.read_bytes())
    data[:4] = bytes(b ^ 0xFF for b in data[:4])
    path.write_bytes(bytes(data))


def _object(root: Path, content: bytes) -> Path:
    import hashlib

    md5 = hashlib.md5(content).hexdigest()
    return root / "files" / "md5" / md5[:2] / md5[2:]


@pytest.mark.slow  # a dozen dvc commands
def test_the_sample_remote_refuses_a_corrupted_object_and_verify_data_names_a_corrupted_file(tmp_path):
    dvc = [sys.executable, "-m", "dvc"]
    project = _git_dvc_project(tmp_path)
    content = (project / "data" / "f1.txt").read_bytes()

    # the workspace checked against data.dvc: all match
    ok = run(["cpdyn", "verify-data", "data.dvc"], project)
    assert ok.returncode == 0 and "data: all 3 files match data.dvc" in ok.stdout

    # a corrupted object in the remote: a fresh pull refuses it (DVC's hash check) instead of restoring it
    _corrupt(_object(tmp_path / "remote", content))
    shutil.rmtree(project / ".dvc" / "cache")
    shutil.rmtree(project / "data")
    pulled = subprocess.run([*dvc, "pull", "-v"], cwd=project, capture_output=True, text=True, timeout=120)
    assert pulled.returncode != 0 and "corrupted cache file" in pulled.stdout + pulled.stderr
    assert not (project / "data" / "f1.txt").exists()

    # a corrupted object in the local cache is restored by dvc checkout as it is, and dvc status sees nothing;
    # verify-data names the file and the fix
    project2 = _git_dvc_project(tmp_path / "second")
    _corrupt(_object(project2 / ".dvc" / "cache", content))
    (project2 / "data" / "f1.txt").unlink()
    subprocess.run([*dvc, "checkout", "-q", "data.dvc"], cwd=project2, check=True, timeout=120)
    assert (project2 / "data" / "f1.txt").read_bytes() != content
    bad = run(["cpdyn", "verify-data", "data.dvc"], project2)
    assert bad.returncode == 2
    (line,) = [ln for ln in bad.stderr.splitlines() if "f1.txt" in ln]
    assert line.startswith("data/f1.txt: its bytes differ from data.dvc (md5 ") and "dvc pull data.dvc" in line
    (project2 / "data" / "f0.txt").unlink()
    (project2 / "data" / "extra.txt").write_text("not tracked\n")
    bad = run(["cpdyn", "verify-data", "data.dvc"], project2)
    assert "data/f0.txt: missing; restore it with dvc checkout data.dvc" in bad.stderr
    assert "data/extra.txt: not tracked by data.dvc" in bad.stderr


@pytest.mark.slow  # a papermill kernel
def test_ctrl_c_stops_the_kernel_and_prints_one_line(tmp_path):
    from cpdyn.notebook_run import INTERRUPTED

    marker = tmp_path / "kernel.pid"
    nb = nbformat.v4.new_notebook()
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    nb.cells = [
        nbformat.v4.new_code_cell(
            "import os, pathlib, sys, time\n"
            f"pathlib.Path({str(marker)!r}).write_text(f'{{os.getpid()}} {{sys.argv[sys.argv.index(\"-f\") + 1]}}')\n"
            "time.sleep(120)"
        )
    ]
    nbformat.write(nb, tmp_path / "in.ipynb")
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}:{os.environ['PATH']}"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "cpdyn.notebook_run", "-k", "python3", "in.ipynb", "out.ipynb"],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        start_new_session=True,  # a process group of its own, as a terminal's foreground job
    )
    deadline = time.time() + 90
    while not marker.exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.2)
    assert marker.exists(), proc.communicate(timeout=30)
    kernel, connection_file = marker.read_text().split(" ", 1)
    kernel = int(kernel)
    assert Path(connection_file).is_file()
    os.killpg(proc.pid, signal.SIGINT)  # what Ctrl-C sends to the foreground job
    out, err = proc.communicate(timeout=60)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert proc.returncode == 130 and lines[-1] == INTERRUPTED, err[-3000:]
    assert "Traceback" not in err and "ZMQError" not in err
    time.sleep(1)
    assert not Path(f"/proc/{kernel}").exists() or "zombie" in Path(f"/proc/{kernel}/status").read_text().lower()
    assert not Path(connection_file).exists()  # the kernel's connection file not left behind


def _low_memory():
    resource.setrlimit(resource.RLIMIT_AS, (2_500_000 * 1024, 2_500_000 * 1024))  # ulimit -v 2500000


def test_too_little_memory_for_torch_is_one_line(tmp_path):
    done = subprocess.run(
        [sys.executable, "-m", "cpdyn.cli", "check-params", str(REPO / "params.yaml")],
        capture_output=True,
        text=True,
        timeout=120,
        preexec_fn=_low_memory,
        cwd=REPO,
    )
    if done.returncode == 0:
        pytest.skip("torch loads within 2.5 GB of address space on this machine")
    lines = [ln for ln in done.stderr.splitlines() if ln.strip()]
    assert done.returncode == 2 and len(lines) == 1, done.stderr[-2000:]
    assert lines[0].startswith("cpdyn check-params: error: torch could not be loaded, probably for lack of memory")
    assert "failed to map segment" in lines[0]


def test_a_low_memory_import_error_is_worded_and_any_other_is_not():
    from cpdyn.errors import describe_import_error

    text = describe_import_error(ImportError("libtorch_cpu.so: failed to map segment from shared object"))
    assert text.startswith("torch could not be loaded, probably for lack of memory") and "libtorch_cpu.so" in text
    assert describe_import_error(ImportError("No module named 'torchvision'")) is None
    assert describe_import_error(OSError("failed to map segment")) is None
    assert json.dumps(text)  # one printable line
    assert "\n" not in text
