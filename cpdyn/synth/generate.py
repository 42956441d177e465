"""``cpdyn synth``: simulate every drop of every garment and write raw capture sessions.

Raw capture layout (what ``cpdyn import`` reads as layout "raw")::

    OUT/
      session.json                      camera intrinsics, fps, resolution, seed, command
      catalogue.csv                     one row per garment: shape, number, grams, weight class, fabric
      {shape}_{n}/move{k}/              one drop (n = garment 1..4, k = drop 1..10)
          rgb/{frame:03d}.jpg           RGB, 8-bit (JPEG q90, or .png with --rgb-format png)
          depth/{frame:03d}.png         depth, uint16 millimetres, 0 = no reading
          mask/{frame:03d}.png          ground-truth garment mask, 0/255
          frames.csv                    frame, timestamp_s, phase, grasped, centroid_height_m

Frames are numbered from 001. Each drop is written into a temporary folder and
renamed into place when complete, so a killed run never leaves a partial drop.
"""

from __future__ import annotations

import json
import os
import shlex
import sys
from concurrent.futures import as_completed
from dataclasses import asdict, dataclass, field
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
from tqdm.auto import tqdm

from cpdyn import stage_files as files
from cpdyn.atomic import atomic_dir, write_csv, write_json
from cpdyn.errors import CpdynError, ParamError, check_path_text
from cpdyn.labels import DEFAULT_WEIGHT_THRESHOLDS_G, SHAPES
from cpdyn.synth.camera import XtionCamera
from cpdyn.synth.garments import DEFAULT_CATALOGUE, GarmentSpec, catalogue_table
from cpdyn.synth.simulate import DropConfig, simulate_drop
from cpdyn.workers import process_pool

MAX_FRAMES = 10_000
MIN_FPS, MAX_FPS = 1.0, 120.0
MAX_DROP_BYTES = 4 * 2**30
MIN_MESH_SPACING_M, MAX_MESH_SPACING_M = 0.005, 0.2
GENERATOR_VERSION = "2"  # 2: own cloth solver with air drag, own renderer


@dataclass(frozen=True)
class SynthConfig:
    seed: int = 0
    shapes: tuple[str, ...] = SHAPES
    garments_per_shape: int | None = None  # default catalogue: 4; a user catalogue: all its garments
    catalogue: tuple[GarmentSpec, ...] | None = None  # None: DEFAULT_CATALOGUE
    drops: int = 10
    frames: int = 200
    fps: float = 30.0
    width: int = 640
    height: int = 480
    rgb_format: str = "jpg"
    png_compression: int = 3  # zlib level for depth/mask PNGs: 9 is ~10x slower to write at 640x480, ~10% smaller
    weight_thresholds_g: tuple[float, float] = DEFAULT_WEIGHT_THRESHOLDS_G
    drop: DropConfig = field(default_factory=DropConfig)

    def check(self) -> None:
        """Every value in its domain, and the run within memory, before anything is written (``ParamError``
        naming the option and the fix)."""
        bounds = (  # option, value, lowest, highest, why
            ("--seed", self.seed, 0, 2**63 - 1, "a seed is a whole number >= 0"),
            ("--drops", self.drops, 1, 1000, "drops per garment"),
            ("--frames", self.frames, 1, MAX_FRAMES, "frames per drop"),
            ("--fps", self.fps, MIN_FPS, MAX_FPS, "the Xtion records at up to 60 Hz; the physics steps at 120 Hz"),
            ("--width", self.width, 16, 1280, "the Xtion's largest mode is 1280x1024"),
            ("--height", self.height, 16, 1024, "the Xtion's largest mode is 1280x1024"),
            ("--png-compression", self.png_compression, 0, 9, "zlib levels"),
        )
        for option, value, lo, hi, why in bounds:
            if isinstance(value, bool) or not lo <= value <= hi:
                raise ParamError(f"{option} must be in {lo:g}..{hi:g} ({why}), got {value!r}")
        drop_bytes = self.frames * self.width * self.height * 6  # RGB 3 + depth 2 + mask 1 bytes per pixel
        if drop_bytes > MAX_DROP_BYTES:
            raise ParamError(
                f"one drop of {self.frames} frames at {self.width}x{self.height} needs {drop_bytes / 2**30:.1f} GiB "
                f"in memory, above the {MAX_DROP_BYTES / 2**30:.0f} GiB cpdyn synth allows per worker; lower --frames "
                "or the resolution"
            )
        spacing = self.drop.mesh_spacing_m
        if not MIN_MESH_SPACING_M <= spacing <= MAX_MESH_SPACING_M:
            raise ParamError(
                f"--mesh-spacing must be in {MIN_MESH_SPACING_M:g}..{MAX_MESH_SPACING_M:g} m, got {spacing:g}"
            )
        for g in self.garments():
            side = min(np.ptp(np.concatenate(g.polygons()), axis=0))
            if side < 4 * spacing:
                raise ParamError(
                    f"--mesh-spacing {spacing:g} m is too coarse for {g.garment_id}, whose pattern is {side:.3f} m "
                    f"across at its narrowest: the mesh needs at least 4 nodes across it; use --mesh-spacing "
                    f"{side / 4:.3g} or less"
                )

    def camera(self) -> XtionCamera:
        return XtionCamera().scaled(self.width, self.height)

    def all_garments(self) -> tuple[GarmentSpec, ...]:
        return self.catalogue if self.catalogue is not None else DEFAULT_CATALOGUE

    def garments(self) -> list[GarmentSpec]:
        unknown = set(self.shapes) - set(SHAPES)
        if unknown:
            raise ParamError(f"unknown shape(s) {sorted(unknown)}; expected some of {', '.join(SHAPES)}")
        per_shape = self.garments_per_shape
        if per_shape is not None and per_shape < 1:
            raise ParamError(f"--garments-per-shape must be >= 1, got {per_shape}")
        if self.catalogue is None and per_shape is not None and per_shape > 4:
            raise ParamError("the default catalogue has 4 garments per shape; --garments-per-shape must be 1..4")
        chosen = [
            g for g in self.all_garments() if g.shape in self.shapes and (per_shape is None or g.number <= per_shape)
        ]
        if not chosen:
            raise ParamError(f"no garment of the catalogue has a shape among {', '.join(self.shapes)}")
        return chosen


def _drop_seed(seed: int, garment_index: int, drop: int) -> np.random.SeedSequence:
    # One stream per (garment, drop): the output does not depend on the order the workers run in.
    return np.random.SeedSequence([seed, garment_index, drop])


def _write_drop(job) -> tuple[str, int, int]:
    cfg, spec, garment_index, drop, out_dir = job
    final = Path(out_dir) / spec.garment_id / f"move{drop}"
    if (final / files.DROP_TRUTH).exists():  # finished by an earlier, interrupted run with the same config
        return spec.garment_id, drop, 0
    drop_cfg = DropConfig(**{**asdict(cfg.drop), "frames": cfg.frames, "fps": cfg.fps})
    rec = simulate_drop(spec, cfg.camera(), drop_cfg, _drop_seed(cfg.seed, garment_index, drop))
    with atomic_dir(final) as tmp:
        for sub in ("rgb", "depth", "mask"):
            (tmp / sub).mkdir()
        for f in range(cfg.frames):
            name = f"{f + 1:03d}"
            bgr = cv2.cvtColor(rec.rgb[f], cv2.COLOR_RGB2BGR)
            if cfg.rgb_format == "jpg":
                # full-resolution chroma (4:4:4): 4:2:0 bleeds the green background into the garment's edge,
                # which cost 0.05 mask IoU at 160x120 (0.94 against 0.985 with 4:4:4 or PNG)
                cv2.imwrite(
                    str(tmp / "rgb" / f"{name}.jpg"),
                    bgr,
                    [
                        cv2.IMWRITE_JPEG_QUALITY,
                        90,
                        cv2.IMWRITE_JPEG_SAMPLING_FACTOR,
                        cv2.IMWRITE_JPEG_SAMPLING_FACTOR_444,
                    ],
                )
            else:
                cv2.imwrite(str(tmp / "rgb" / f"{name}.png"), bgr, [cv2.IMWRITE_PNG_COMPRESSION, cfg.png_compression])
            cv2.imwrite(
                str(tmp / "depth" / f"{name}.png"), rec.depth_mm[f], [cv2.IMWRITE_PNG_COMPRESSION, cfg.png_compression]
            )
            cv2.imwrite(
                str(tmp / "mask" / f"{name}.png"),
                rec.mask[f].astype(np.uint8) * 255,
                [cv2.IMWRITE_PNG_COMPRESSION, cfg.png_compression],
            )
        pd.DataFrame(
            {
                "frame": np.arange(1, cfg.frames + 1),
                "timestamp_s": np.round(np.arange(cfg.frames) / cfg.fps, 6),
                "phase": rec.phase,
                "grasped": rec.grasped.astype(int),
                "centroid_height_m": np.round(rec.centroid_height_m, 5),
            }
        ).to_csv(tmp / files.DROP_TRUTH, index=False)
    return spec.garment_id, drop, cfg.frames


def generate(
    cfg: SynthConfig,
    out_dir: str | os.PathLike,
    workers: int | None = None,
    progress: bool = True,
    command: str | None = None,
) -> Path:
    """Simulate and write every drop; returns the output folder. Deterministic for a given config.

    Every value is checked before anything is written. A run that ends before its first drop is written
    removes the session files it wrote, and a session without any finished drop (left by such a run that was
    killed) may be taken over by another configuration."""
    if cfg.rgb_format not in ("jpg", "png"):
        raise ParamError(f"rgb_format must be 'jpg' or 'png', got {cfg.rgb_format!r}")
    cfg.check()
    out = Path(out_dir)
    check_path_text(out, "--out")
    if out.exists() and not out.is_dir():
        raise CpdynError(f"--out {out} is a file; give a folder for the capture session")
    session = out / files.SESSION
    cfg_dict = json.loads(json.dumps(asdict(cfg)))
    if session.exists():
        try:
            previous = json.loads(session.read_text())
        except (UnicodeDecodeError, json.JSONDecodeError):
            previous = {}
        started = any(out.glob("*_*/move*/frames.csv"))
        if started and (not isinstance(previous, dict) or previous.get("config") != cfg_dict):
            raise CpdynError(
                f"{session} was written by a different synth configuration; "
                f"write to an empty folder, or delete {out} to regenerate."
            )
    elif out.is_dir() and any(out.iterdir()):
        raise CpdynError(
            f"--out {out} is not empty and holds no cpdyn synth session (no session.json): synth writes only into "
            "a new or empty folder, or into one of its own sessions to finish it"
        )
    out.mkdir(parents=True, exist_ok=True)
    try:
        _write_session(cfg, out, workers, progress, command)
    except BaseException:
        if not any(out.glob("*_*/move*/frames.csv")):  # no drop finished: leave nothing that looks like a session
            for name in ("session.json", "catalogue.csv"):
                (out / name).unlink(missing_ok=True)
            for folder in out.glob("*_*"):
                if folder.is_dir() and not any(folder.iterdir()):
                    folder.rmdir()
        raise
    return out


def _write_session(cfg: SynthConfig, out: Path, workers: int | None, progress: bool, command: str | None) -> None:
    session = out / files.SESSION
    cfg_dict = json.loads(json.dumps(asdict(cfg)))
    cam = cfg.camera()
    write_json(
        session,
        {
            "layout": "cpdyn-raw",
            "generator_version": GENERATOR_VERSION,
            "command": command,
            "config": cfg_dict,
            "camera": {**asdict(cam), "cx": cam.width / 2, "cy": cam.height / 2},
            "fps": cfg.fps,
            "width": cfg.width,
            "height": cfg.height,
            "frames_per_drop": cfg.frames,
        },
    )
    garments = cfg.garments()
    write_csv(out / files.CATALOGUE, pd.DataFrame(catalogue_table(garments, cfg.weight_thresholds_g)))
    everything = cfg.all_garments()  # a garment's random streams follow its place in the whole catalogue
    jobs = [(cfg, g, everything.index(g), k, str(out)) for g in garments for k in range(1, cfg.drops + 1)]
    workers = workers or os.cpu_count() or 1
    bar = tqdm(total=len(jobs) * cfg.frames, unit="frame", desc="synth", disable=not progress)
    if workers == 1:
        for job in jobs:
            bar.update(_write_drop(job)[2])
    else:
        with process_pool(workers) as pool:
            for future in as_completed([pool.submit(_write_drop, job) for job in jobs]):
                bar.update(future.result()[2])
    bar.close()


def command_line() -> str:
    return "cpdyn " + " ".join(shlex.quote(a) for a in sys.argv[1:])
