"""Vision in the loop: a fiducial marker on the end effector, rendered and detected.

Optional (``pip install -e '.[vision]'`` in the clone: OpenCV's contrib build, headless); :mod:`cv2` is
imported only when a marker is rendered or detected. :class:`Marker` is the physical marker
(a square ArUco tag on a plate, its corners in the end-effector frame) and its image;
:func:`render` warps it into a camera frame with the homography of the TRUE camera;
:class:`MarkerDetector` finds ArUco or AprilTag markers with ``cv2.aruco.ArucoDetector``
(sub-pixel corners, optional undistortion);
:class:`MarkerCamera` is the camera of a simulated run: it renders and detects every frame
and reports the marker's centre (or NaN when it is not found), late by its latency.
"""

from .detect import Detection, MarkerDetector, UnknownDictionary
from .marker import Marker, render
from .sensor import MarkerCamera

__all__ = ["Marker", "render", "MarkerDetector", "Detection", "UnknownDictionary", "MarkerCamera"]
