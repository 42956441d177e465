"""Step 2's segmented video files (``build/segment/{video_id}.npz``): what one holds, read whole
(``load_segmented``) or frame by frame from the page cache (``stored_segmented``, what steps 3-5 train on).

A file is an uncompressed npz of ``SEGMENTED_ARRAYS``, each with one row a frame: uint16 (or uint8) depth
``[T, S, S]``, uint8 RGB ``[T, S, S, 3]``, the mask and the frame numbers. A cut, altered or foreign file (an
object array is never unpickled) is a ``CpdynError`` saying to rerun the segment stage.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from cpdyn.errors import CpdynError

SEGMENTED_ARRAYS = ("depth", "rgb", "mask", "frame")
RERUN = "run the segment stage again (dvc repro -f segment)"


def load_segmented(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """One video's segmented frames, as the segment stage wrote them, read whole."""
    import zipfile
    import zlib

    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile, zlib.error) as err:
        raise CpdynError(f"{path} cannot be read as a segmented video ({type(err).__name__}: {err}): {RERUN}") from None
    return _checked(path, arrays)


def _checked(path, arrays: dict) -> dict:
    missing = [k for k in SEGMENTED_ARRAYS if k not in arrays]
    if missing:
        raise CpdynError(f"{path} lacks the array(s) {', '.join(missing)}: {RERUN}")
    n = len(arrays["frame"])
    bad = [k for k in SEGMENTED_ARRAYS if arrays[k].dtype == object or len(arrays[k]) != n]
    if bad or arrays["depth"].ndim != 3 or arrays["rgb"].ndim != 4:
        raise CpdynError(f"{path}: its arrays do not have the shapes the segment stage writes: {RERUN}")
    return arrays


_OPEN: dict[tuple, int] = {}  # (path, device, inode) -> a descriptor of that file, opened read-only
_OPEN_KEPT = 128


def _descriptor(path: str, inode: tuple) -> int:
    """A read-only descriptor of the file ``path`` (``inode``: its device and inode when located), kept open for
    the next reads (at most ``_OPEN_KEPT``, the oldest closed first); a file replaced since its frames were
    located is an error, not other frames."""
    key = (path, *inode)
    fd = _OPEN.get(key)
    if fd is None:
        if len(_OPEN) >= _OPEN_KEPT:
            os.close(_OPEN.pop(next(iter(_OPEN))))
        fd = os.open(path, os.O_RDONLY)
        st = os.fstat(fd)
        if (st.st_dev, st.st_ino) != tuple(inode):
            os.close(fd)
            raise CpdynError(f"{path} was replaced after its frames were located: load the videos again")
        _OPEN[key] = fd
    return fd


@dataclass(frozen=True, eq=False)
class StoredFrames:
    """One array of a segmented file, a frame a row, left in the file: ``read`` copies the frames asked for
    with one ``pread`` each, through the page cache. Nothing is mapped, so a process holds of step 2's files
    only the frames it copied (the page cache keeps the file's pages once for every process and run that reads
    them, and may drop them), and the file is never written. An array in memory (``holding``, or a compressed
    member) is ``held``."""

    path: str
    offset: int  # the first frame's first byte in the file
    shape: tuple[int, ...]  # [T, ...]
    dtype: np.dtype
    held: np.ndarray | None = None
    inode: tuple = ()  # (device, inode) of the file located

    @staticmethod
    def holding(array: np.ndarray) -> StoredFrames:
        return StoredFrames("", 0, array.shape, array.dtype, array)

    def __len__(self) -> int:
        return self.shape[0]

    @property
    def ndim(self) -> int:
        return len(self.shape)

    @cached_property
    def frame_bytes(self) -> int:
        return int(np.prod(self.shape[1:], dtype=np.int64)) * self.dtype.itemsize

    def read(self, frames, out: np.ndarray | None = None, rows=None) -> np.ndarray:
        """Frames ``frames`` (indices) into ``out[rows]`` (a new array of the stored dtype without ``out``)."""
        frames = np.asarray(frames, np.int64).tolist()
        if out is None:
            out, rows = np.empty((len(frames), *self.shape[1:]), self.dtype), range(len(frames))
        for row, frame in zip(np.asarray(rows).tolist(), frames):
            self.read_frame(frame, out[row : row + 1])
        return out

    def read_frame(self, frame: int, target: np.ndarray) -> None:
        """Frame ``frame`` into ``target`` ``[1, ...]`` (C-contiguous; another dtype is converted)."""
        if not 0 <= frame < self.shape[0]:
            raise IndexError(f"frame {frame} of {len(self)} in {self.path or 'an array'}")
        if self.held is not None:
            target[0] = self.held[frame]
        elif target.dtype != self.dtype:
            buf = np.empty((1, *self.shape[1:]), self.dtype)
            self.read_frame(frame, buf)
            target[0] = buf[0]
        else:
            fd = _descriptor(self.path, self.inode)
            if os.preadv(fd, [target], self.offset + frame * self.frame_bytes) != self.frame_bytes:
                raise CpdynError(f"{self.path} ends before frame {frame} of its {len(self)}: {RERUN}")

    def array(self) -> np.ndarray:
        """Every frame, read."""
        return self.read(np.arange(len(self)))


def stored_segmented(path: str | os.PathLike) -> dict[str, StoredFrames]:
    """``load_segmented`` without reading the frames: where each array's frames lie in the (uncompressed) npz
    file (``StoredFrames``), so that opening a video costs its headers. A member stored without compression
    (``np.savez``) is a ``.npy`` file at an offset of the zip file; a compressed member is read whole."""
    import struct
    import zipfile
    import zlib

    arrays = {}
    try:
        with zipfile.ZipFile(path) as z, open(path, "rb") as f:
            st = os.fstat(f.fileno())
            inode = (st.st_dev, st.st_ino)
            for info in z.infolist():
                key = info.filename.removesuffix(".npy")
                if info.compress_type != zipfile.ZIP_STORED:
                    with z.open(info) as member:
                        held = np.lib.format.read_array(member, allow_pickle=False)
                    arrays[key] = StoredFrames.holding(np.ascontiguousarray(held))
                    continue
                f.seek(info.header_offset)
                local = f.read(30)  # the member's local header: its name and extra field lengths at bytes 26-29
                if local[:4] != b"PK\x03\x04":
                    raise ValueError(f"member {info.filename} has no local header")
                name_len, extra_len = struct.unpack("<HH", local[26:30])
                f.seek(info.header_offset + 30 + name_len + extra_len)
                version = np.lib.format.read_magic(f)
                header = (
                    np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
                )
                shape, fortran, dtype = header(f)
                if dtype.hasobject or (fortran and len(shape) > 1):
                    raise ValueError(f"member {info.filename} holds objects or is stored column-major")
                if not shape:
                    raise ValueError(f"member {info.filename} is a scalar, not frames")
                arrays[key] = StoredFrames(str(path), f.tell(), tuple(shape), dtype, inode=inode)
                end = f.tell() + arrays[key].frame_bytes * shape[0]
                if end > info.header_offset + 30 + name_len + extra_len + info.compress_size:
                    raise ValueError(f"member {info.filename} is shorter than its header says")
    except (OSError, ValueError, EOFError, KeyError, struct.error, zipfile.BadZipFile, zlib.error) as err:
        raise CpdynError(f"{path} cannot be read as a segmented video ({type(err).__name__}: {err}): {RERUN}") from None
    return _checked(path, arrays)
