"""The workspace against its ``.dvc`` file: every file of a DVC-tracked folder hashed and compared with the md5
DVC recorded for it (the ``.dir`` listing in DVC's cache that the ``.dvc`` file names).

    cpdyn verify-data [data.dvc]        (make verify-data)

``dvc status`` trusts the hashes it stored when it checked a file out, so a file restored from a corrupted cache
object (``dvc checkout`` copies the object's bytes as they are) reads as up to date; this reads every byte. Each
file whose bytes differ, each one missing and each one DVC does not track is named, with the fix.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path

from cpdyn.errors import CpdynError


@dataclass
class DataCheck:
    """What ``verify`` found in the folder a ``.dvc`` file tracks."""

    folder: Path
    repo: Path  # the DVC repository it belongs to (its cache holds the objects)
    files: int  # files the listing holds
    changed: list[tuple[str, str, str]] = field(default_factory=list)  # (path, md5 found, md5 recorded)
    missing: list[str] = field(default_factory=list)
    untracked: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not (self.changed or self.missing)


def md5_of(path: Path) -> str:
    h = hashlib.md5()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def cache_object(repo: Path, md5: str) -> Path:
    """Where DVC 3 keeps the object of ``md5`` in ``repo``'s cache."""
    return repo / ".dvc" / "cache" / "files" / "md5" / md5[:2] / md5[2:]


def read_listing(dvc_file: Path) -> tuple[Path, list[dict], Path]:
    """(the tracked folder, DVC's listing of it: relpath and md5 per file, the repository root) of ``dvc_file``."""
    import yaml

    if not dvc_file.is_file():
        raise CpdynError(f"{dvc_file}: no such .dvc file; give the one of the data to check (data.dvc)")
    try:
        outs = yaml.safe_load(dvc_file.read_text())["outs"]
        (out,) = outs
        md5, rel = str(out["md5"]), str(out["path"])
    except (yaml.YAMLError, KeyError, TypeError, ValueError) as err:
        raise CpdynError(f"{dvc_file}: not a .dvc file of one tracked folder ({err}); restore it with git") from None
    if not md5.endswith(".dir"):
        raise CpdynError(f"{dvc_file}: tracks a file, not a folder; dvc status {dvc_file} checks it")
    repo = next(
        (p for p in [dvc_file.parent.resolve(), *dvc_file.parent.resolve().parents] if (p / ".dvc").is_dir()), None
    )
    if repo is None:
        raise CpdynError(f"{dvc_file}: not inside a DVC repository (no .dvc folder above it)")
    listing = cache_object(repo, md5.removesuffix(".dir")).with_suffix(".dir")
    if not listing.is_file():
        raise CpdynError(f"{listing}: DVC's listing of {rel} is not in the cache; run dvc fetch {dvc_file.name} first")
    if md5_of(listing) != md5.removesuffix(".dir"):
        raise CpdynError(
            f"{listing}: DVC's listing of {rel} is corrupted (its md5 is not its name); delete it and run "
            f"dvc pull {dvc_file.name}"
        )
    return dvc_file.parent / rel, json.loads(listing.read_text()), repo


def verify(dvc_file: str | Path, progress=False) -> DataCheck:
    """Every file of the folder ``dvc_file`` tracks, hashed against DVC's record."""
    from cpdyn.progress import bar

    folder, entries, repo = read_listing(Path(dvc_file))
    check = DataCheck(folder, repo, len(entries))
    recorded = {e["relpath"]: e["md5"] for e in entries}
    for rel, md5 in bar(recorded.items(), progress, desc="hashing", unit="file", total=len(recorded)):
        path = folder / rel
        if not path.is_file():
            check.missing.append(rel)
        elif (found := md5_of(path)) != md5:
            check.changed.append((rel, found, md5))
    if folder.is_dir():
        present = {p.relative_to(folder).as_posix() for p in folder.rglob("*") if p.is_file()}
        check.untracked = sorted(present - set(recorded))
    return check


def report(check: DataCheck, dvc_file: str | Path) -> list[str]:
    """The lines ``cpdyn verify-data`` prints: one per fault, with the fix, or one saying all match."""
    name = Path(dvc_file).name
    lines = []
    for rel, found, md5 in check.changed:
        lines.append(
            f"{check.folder / rel}: its bytes differ from {name} (md5 {found}, recorded {md5}): if the cache object "
            f"{cache_object(check.repo, md5)} is corrupted too, delete it; then dvc pull {name} (the remote verifies "
            f"what it serves) and dvc checkout --force {name}"
        )
    lines += [f"{check.folder / rel}: missing; restore it with dvc checkout {name}" for rel in check.missing]
    lines += [f"{check.folder / rel}: not tracked by {name} (left as it is)" for rel in check.untracked]
    if check.ok:
        lines.append(f"{check.folder}: all {check.files} files match {name} (each hashed)")
    return lines
