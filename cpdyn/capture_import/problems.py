"""What the import found wrong: one ``Problem`` per file, video, garment or dataset, and the one error."""

from __future__ import annotations

from dataclasses import dataclass

from cpdyn.errors import CpdynError


class CaptureImportError(CpdynError):
    pass


@dataclass(frozen=True)
class Problem:
    path: str
    reason: str
    fix: str
    scope: str = "frame"  # frame | gap | video | garment | dataset | companion
    video_id: str = ""
    frame: int = -1

    def line(self) -> str:
        return f"{self.path}: {self.reason} ({self.fix})"


def frame_problem(path: str, reason: str, fix: str, video_id: str, frame: int) -> Problem:
    """A problem of one frame file: the frame is left out (``on_error: skip``)."""
    return Problem(path, reason, fix, "frame", video_id, frame)
