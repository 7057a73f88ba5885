"""A video file of rendered frames, written atomically: ``--video FILE.mp4``.

:class:`VideoFile` takes grey (H, W) or BGR (H, W, 3) uint8 frames (call it with each) and
writes them with OpenCV's ``VideoWriter`` (``mp4v`` for ``.mp4``, ``MJPG`` for ``.avi``) to a
temporary file beside the target; :meth:`VideoFile.close` renames it into place, so the file
is either absent or complete. :meth:`VideoFile.discard` drops it (a run that failed).
"""

from __future__ import annotations

import os
import tempfile

import numpy as np

from ..errors import InputError, OutputError
from .detect import load_cv2

__all__ = ["VideoFile", "CODECS"]

#: file extension -> OpenCV fourcc
CODECS = {".mp4": "mp4v", ".avi": "MJPG"}


class VideoFile:
    """Frames of ``width`` x ``height`` [px] at ``fps`` [Hz] into ``path`` (module docstring)."""

    def __init__(self, path: str, width: int, height: int, fps: float):
        ext = os.path.splitext(str(path))[1].lower()
        if ext not in CODECS:
            raise InputError(f"video file {path!r} must end in {' or '.join(CODECS)}")
        if not (np.isfinite(fps) and fps > 0):
            raise InputError(f"video frame rate must be > 0 Hz, got {fps!r}")
        self.cv2 = cv2 = load_cv2()
        self.path, self.size = os.path.abspath(path), (int(width), int(height))
        folder = os.path.dirname(self.path)
        try:
            fd, self._tmp = tempfile.mkstemp(dir=folder, prefix="." + os.path.basename(path) + ".",
                                             suffix=ext)
            os.close(fd)
        except OSError as exc:
            raise OutputError(folder, f"cannot write here ({exc.strerror or exc})") from None
        self._writer = cv2.VideoWriter(self._tmp, cv2.VideoWriter_fourcc(*CODECS[ext]),
                                       float(fps), self.size, True)
        if not self._writer.isOpened():
            self.discard()
            raise OutputError(folder, f"OpenCV cannot write {ext} video here")
        self.frames = 0

    def __call__(self, frame) -> None:
        """Append one frame (grey or BGR uint8, of the file's size)."""
        img = np.asarray(frame)
        if img.dtype != np.uint8 or img.shape[:2] != self.size[::-1]:
            raise InputError(f"a video frame must be uint8 {self.size[1]}x{self.size[0]}, got "
                             f"{img.dtype} {img.shape}")
        if img.ndim == 2:
            img = self.cv2.cvtColor(img, self.cv2.COLOR_GRAY2BGR)
        self._writer.write(img)
        self.frames += 1

    def close(self) -> str:
        """Finish the file and move it into place; returns its path."""
        if self._writer is not None:
            self._writer.release()
            self._writer = None
            os.replace(self._tmp, self.path)
        return self.path

    def discard(self) -> None:
        """Drop the partial file (nothing is left at the target)."""
        if getattr(self, "_writer", None) is not None:
            self._writer.release()
        self._writer = None
        if os.path.exists(self._tmp):
            os.remove(self._tmp)
