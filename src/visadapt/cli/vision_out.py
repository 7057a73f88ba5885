"""What ``visadapt run --vision`` writes beside each law's results: the detector's line, the
per-frame records (``vision_frames.npz``) and the ``--video`` clip."""

from __future__ import annotations

import io
import os

import numpy as np

from ..runtime.storage import atomic_write

__all__ = ["detector_line", "save_frames", "video_writer"]


def detector_line(acc: dict) -> str:
    """One line: frames, lost and occluded, corner and centre errors [px] (mean / p95 / max),
    median render and detection times [ms]."""
    head = (f"detector on {acc['frames']} frames ({acc['lost']} lost, {acc['occluded']} "
            f"occluded)")
    k, c = acc.get("corner_error_px"), acc.get("centre_error_px")
    if not k:
        return head + ": never found"
    rend, det = acc["render_ms"], acc["detect_ms"]
    return (f"{head}: corners {k['mean']:.3f} / {k['p95']:.3f} / {k['max']:.3f} px, centre "
            f"{c['mean']:.3f} / {c['p95']:.3f} / {c['max']:.3f} px (mean / p95 / max), render "
            f"{rend['median']:.2f} ms, detect {det['median']:.2f} ms ({acc['render']})")


def save_frames(res, folder: str) -> str | None:
    """``vision_frames.npz`` in ``folder`` (atomic): per frame the true and detected corners
    (F, 4, 2) [px], render and detection times [ms] and state (0 detected, 1 lost,
    2 occluded, 3 hidden)."""
    frames = getattr(res, "vision_frames", None)
    if frames is None:
        return None
    buf = io.BytesIO()
    np.savez_compressed(buf, **frames)
    os.makedirs(folder, exist_ok=True)
    path = os.path.join(folder, "vision_frames.npz")
    atomic_write(path, buf.getvalue())
    return path


def video_writer(path: str, camera, fps: float):
    """A :class:`~visadapt.vision.video.VideoFile` for ``camera``'s frames at ``fps`` [Hz]."""
    from ..vision.video import VideoFile

    return VideoFile(path, int(camera.width), int(camera.height), fps)
