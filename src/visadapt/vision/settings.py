"""What a simulated camera run sees and measures: one checked record of the vision options.

:class:`VisionSettings` holds the detector (``"aruco"`` or ``"apriltag"``, with a dictionary
of :data:`~visadapt.vision.detect.DICTIONARIES`), the renderer (``"tag"``: the tag warped
alone; ``"robot"``: the MuJoCo scene with the arm), the measurement (``"centre"``: the marker's
centre, one feature point; ``"marker"``: its four corners, four feature points), the camera
(rate, latency, image noise, exposure), the marker (side, id, standoff from the feature point
towards the camera) and the seeded hidden-frame fraction. Every value is checked on
construction (an :class:`~visadapt.errors.InputError` naming it and what is valid).

:meth:`VisionSettings.marker_for` mounts the marker on the arm facing the camera at the start
pose; :meth:`VisionSettings.robot_for` gives the arm whose feature points the measurement
delivers (the marker's centre, or its corners in the detector's order).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from ..errors import InputError
from .detect import REFINEMENTS, dictionary_name
from .marker import Marker
from .sensor import MEASUREMENTS, RENDERERS

__all__ = ["VisionSettings", "DETECTORS", "DEFAULT_STANDOFF"]

#: detector -> its default dictionary
DETECTORS = {"aruco": "4x4_50", "apriltag": "apriltag_36h11"}
#: the marker's default standoff with ``render="robot"`` [m]: in front of a gripper (the Panda hand)
DEFAULT_STANDOFF = 0.12


@dataclass(frozen=True)
class VisionSettings:
    """The vision options of a run (module docstring).

    Attributes:
        detector: "aruco" or "apriltag"; dictionary: its dictionary (None: 4x4_50 for ArUco,
            apriltag_36h11 for AprilTag); refine: corner refinement.
        render: "tag" or "robot"; features: "centre" or "marker".
        camera_hz [Hz], latency_frames [frames]: the camera; noise: Gaussian image noise
            [grey levels of 255]; exposure: motion-blur exposure [s] (robot only);
            exposure_noise: relative std of a per-frame gain (robot only).
        marker_side [m], marker_id; standoff: the marker's centre moved this far from the
            feature point towards the camera [m] (None: 0.12 with "robot", else 0).
        drop: fraction of frames with the marker hidden (lost); seed: noise and drop seed.
    """

    detector: str = "aruco"
    dictionary: str | None = None
    refine: str = "subpix"
    render: str = "tag"
    features: str = "centre"
    camera_hz: float = 30.0
    latency_frames: int = 1
    noise: float = 0.0
    exposure: float = 0.0
    exposure_noise: float = 0.0
    marker_side: float = 0.08
    marker_id: int = 0
    standoff: float | None = None
    drop: float = 0.0
    seed: int = 0

    def __post_init__(self):
        def one_of(name, valid):
            if getattr(self, name) not in valid:
                raise InputError(f"unknown vision {name} {getattr(self, name)!r}; valid: "
                                 f"{', '.join(valid)}")

        one_of("detector", tuple(DETECTORS))
        one_of("render", RENDERERS)
        one_of("features", MEASUREMENTS)
        one_of("refine", tuple(REFINEMENTS))
        name = dictionary_name(self.dictionary or DETECTORS[self.detector])
        if (self.detector == "apriltag") != name.startswith("apriltag"):
            raise InputError(f"marker dictionary {name!r} does not belong to the {self.detector} "
                             f"detector (e.g. {DETECTORS[self.detector]})")
        object.__setattr__(self, "dictionary", name)
        for key, lo, strict in (("camera_hz", 0.0, True), ("marker_side", 0.0, True),
                                ("noise", 0.0, False), ("exposure", 0.0, False),
                                ("exposure_noise", 0.0, False)):
            v = getattr(self, key)
            if not (isinstance(v, int | float) and math.isfinite(v) and (v > lo if strict
                                                                        else v >= lo)):
                raise InputError(f"vision {key} must be {'>' if strict else '>='} {lo:g}, got {v!r}")
        for key in ("latency_frames", "marker_id", "seed"):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise InputError(f"vision {key} must be an integer >= 0, got {v!r}")
        if not (isinstance(self.drop, int | float) and 0.0 <= self.drop < 1.0):
            raise InputError(f"vision drop must be a fraction in [0, 1), got {self.drop!r}")
        if self.standoff is not None and not (isinstance(self.standoff, int | float)
                                              and math.isfinite(self.standoff)):
            raise InputError(f"vision standoff must be a finite distance [m], got {self.standoff!r}")
        if self.render == "tag" and (self.exposure or self.exposure_noise):
            raise InputError("exposure and exposure noise need the rendered scene (render 'robot')")

    @property
    def marker_standoff(self) -> float:
        """The standoff in use [m] (module docstring)."""
        if self.standoff is not None:
            return float(self.standoff)
        return DEFAULT_STANDOFF if self.render == "robot" else 0.0

    def marker_for(self, robot, camera, q0) -> Marker:
        """The marker centred on ``robot``'s first feature point (moved by the standoff),
        facing ``camera`` squarely at configuration ``q0`` [rad]."""
        return Marker.facing(robot, camera, q0, self.marker_side, standoff=self.marker_standoff,
                             dictionary=self.dictionary, marker_id=self.marker_id)

    def robot_for(self, robot, marker: Marker):
        """``robot`` with the feature points this measurement delivers: the marker's centre
        (1 point) or its corners (4, the detector's order), in the end-effector frame [m]."""
        pts = marker.corners() if self.features == "marker" else marker.centre[None, :]
        return robot.with_features(pts)

    def changes_features(self) -> bool:
        """Whether the run's feature points differ from the robot's single one."""
        return self.features == "marker" or self.marker_standoff != 0.0

    def scene(self) -> dict:
        """The :class:`~visadapt.vision.scene.SceneRenderer` options of these settings."""
        return {"exposure": self.exposure, "exposure_noise": self.exposure_noise}

    def to_dict(self) -> dict:
        """JSON-ready settings (units as the attributes)."""
        out = asdict(self)
        out["standoff"] = self.marker_standoff
        return out
