"""``--video``: rendered frames into a video file, written atomically."""

from __future__ import annotations

import os

import numpy as np
import pytest

cv2 = pytest.importorskip("cv2")

from visadapt.errors import InputError  # noqa: E402
from visadapt.vision.video import VideoFile  # noqa: E402


def test_frames_are_written_and_the_file_appears_only_when_complete(tmp_path):
    path = tmp_path / "clip.mp4"
    video = VideoFile(str(path), 64, 48, 30.0)
    for k in range(5):
        video(np.full((48, 64), 40 * k, np.uint8))
    assert not path.exists()  # still a temporary file beside it
    assert video.close() == str(path) and path.exists()
    cap = cv2.VideoCapture(str(path))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 5 and cap.get(cv2.CAP_PROP_FPS) == 30.0
    ok, frame = cap.read()
    assert ok and frame.shape == (48, 64, 3) and abs(int(frame.mean())) < 10
    assert os.listdir(tmp_path) == ["clip.mp4"]


def test_a_discarded_video_leaves_nothing_and_bad_input_is_refused(tmp_path):
    video = VideoFile(str(tmp_path / "clip.avi"), 64, 48, 10.0)
    video(np.zeros((48, 64, 3), np.uint8))
    with pytest.raises(InputError, match="uint8 48x64"):
        video(np.zeros((40, 64), np.uint8))
    video.discard()
    assert os.listdir(tmp_path) == []
    with pytest.raises(InputError, match=".mp4 or .avi"):
        VideoFile(str(tmp_path / "clip.gif"), 64, 48, 10.0)
