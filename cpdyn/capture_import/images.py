"""Image files: the size a PNG or JPEG declares in its header, and what decoding one finds (never raises)."""

from __future__ import annotations

import functools
import os
import re
import struct

import cv2
import numpy as np
from tqdm.auto import tqdm

from cpdyn.workers import process_pool


def declared_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) an image file declares in its header (PNG IHDR, JPEG SOFn), read before any decoding."""
    if data.startswith(b"\x89PNG\r\n\x1a\n") and len(data) >= 24 and data[12:16] == b"IHDR":
        return struct.unpack(">II", data[16:24])
    if data.startswith(b"\xff\xd8"):
        i = 2
        while i + 9 < len(data):
            if data[i] != 0xFF:
                return None
            marker = data[i + 1]
            if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:  # markers without a length
                i += 2
                continue
            length = struct.unpack(">H", data[i + 2 : i + 4])[0]
            if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):  # start of frame
                height, width = struct.unpack(">HH", data[i + 5 : i + 9])
                return width, height
            i += 2 + length
    return None


def inspect_image(path: str, max_pixels: int) -> dict:
    """Decode one image file and report what it is; never raises. Only regular files are opened, and an
    image whose header declares more than ``max_pixels`` pixels is refused before it is decoded."""
    info = {
        "path": path,
        "ok": False,
        "reason": "",
        "height": 0,
        "width": 0,
        "bits": 0,
        "channels": 0,
        "grey": False,
        "all_zero": False,
    }
    try:
        if not os.path.isfile(path):  # a FIFO or a device would block or never end
            info["reason"] = "is not a regular file (a FIFO, device or folder)"
            return info
        with open(path, "rb") as fh:
            data = fh.read()
    except OSError as exc:
        info["reason"] = f"cannot be read ({exc.strerror})"
        return info
    lower = path.lower()
    if lower.endswith(".png") and (not data.startswith(b"\x89PNG\r\n\x1a\n") or b"IEND" not in data[-12:]):
        info["reason"] = "is a truncated or corrupt PNG (no PNG signature or no IEND chunk at the end)"
        return info
    if lower.endswith((".jpg", ".jpeg")) and (
        not data.startswith(b"\xff\xd8") or not data.rstrip(b"\x00").endswith(b"\xff\xd9")
    ):
        info["reason"] = "is a truncated or corrupt JPEG (missing start or end marker)"
        return info
    size = declared_size(data)
    if size is None:
        info["reason"] = "has no readable PNG or JPEG header (corrupt file)"
        return info
    if size[0] * size[1] > max_pixels or 0 in size:
        info["reason"] = (
            f"declares {size[0]}x{size[1]} pixels: not decoded, the limit is {max_pixels} pixels "
            "(import.max_image_pixels)"
        )
        return info
    img, warning = _decode_jpeg(data) if data.startswith(b"\xff\xd8") else (_imdecode(data), "")
    if img is None:
        info["reason"] = "cannot be decoded as an image (corrupt file)"
        return info
    if warning:
        info["reason"] = f"is a corrupt image: the decoder warns {warning!r} (part of the picture is made up)"
        return info
    info.update(
        ok=True,
        height=int(img.shape[0]),
        width=int(img.shape[1]),
        bits=int(img.dtype.itemsize * 8),
        channels=1 if img.ndim == 2 else int(img.shape[2]),
        grey=img.ndim == 2 or bool((img[..., :3] == img[..., :1]).all()),  # one value per pixel, maybe stored 3 times
        all_zero=not bool(img.any()),
    )
    return info


def _imdecode(data: bytes) -> np.ndarray | None:
    return cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)


def _decode_jpeg(data: bytes) -> tuple[np.ndarray | None, str]:
    """``cv2.imdecode`` of JPEG ``data``, and what the decoder printed: libjpeg's warnings ("Corrupt JPEG data:
    premature end of data segment") go to the process's stderr, and the picture it returns is then partly
    filled in, so a warning means a corrupt file."""
    import tempfile

    with tempfile.TemporaryFile() as sink:
        saved = os.dup(2)
        try:
            os.dup2(sink.fileno(), 2)
            img = _imdecode(data)
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        sink.seek(0)
        said = sink.read().decode("utf-8", "replace").strip()
    warning = next((line.strip() for line in said.splitlines() if re.search(r"corrupt|premature", line, re.I)), "")
    return img, warning


def inspect_all(paths: list[str], workers: int, progress: bool, max_pixels: int) -> dict[str, dict]:
    inspect = functools.partial(inspect_image, max_pixels=max_pixels)
    if workers <= 1 or len(paths) < 64:
        return {p: inspect(p) for p in tqdm(paths, desc="import: check images", unit="img", disable=not progress)}
    with process_pool(workers) as pool:
        it = pool.map(inspect, paths, chunksize=64)
        return {
            p: r
            for p, r in zip(
                paths,
                tqdm(it, total=len(paths), desc="import: check images", unit="img", disable=not progress),
                strict=True,
            )
        }
