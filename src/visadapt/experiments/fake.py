"""A fake robot driver and a fake marker tracker, with the interfaces of real ones.

What a user writes for their arm looks like this module: a driver that reads the joint state
(its own joint names and order, one angle per joint [rad], velocities [rad/s], a timestamp
[s]) and sends torques [N m] or joint velocities [rad/s] at its rate; a tracker that reports,
when a camera frame has been processed, the feature points' image coordinates [px] and the
frame's capture time. Here the arm is a simulated :class:`~visadapt.sim.Plant` (the
Pinocchio plant, or MuJoCo) and the tracker projects through a TRUE camera the controller
never sees (or renders and detects a marker: :class:`visadapt.vision.MarkerCamera`).

Real drivers block in ``read()`` until the next control cycle; :meth:`FakeDriver.send`
instead lets one period of simulated time pass, so the same loop runs faster than real time.
"""

from __future__ import annotations

import numpy as np

from ..camera.features import FeatureMeasurement
from ..drivers.protocol import DriverBase, DriverClosed
from ..errors import InputError
from ..runtime.frames import CameraFrames
from ..servo.joints import JointMap
from ..sim import make_plant

__all__ = ["FakeDriver", "FakeTracker"]


class FakeDriver(DriverBase):
    """A simulated arm behind the :class:`~visadapt.drivers.Driver` protocol.

    Args:
        robot: the TRUE robot (its inertias drive the plant).
        kind: "torque" (``send`` takes N m) or "velocity" (rad/s).
        rate: the control rate [Hz] (the period must be a multiple of the plant's 1 ms step).
        q0: start configuration (nq,) (default: the neutral one); plant: a
            :class:`~visadapt.sim.Plant` (default: the Pinocchio plant of ``kind``).
        joint_names: the driver's joint order (default: the model's, reversed, plus the
            locked joints, to show the mapping); clock0: the clock at the start [s].

    Attributes:
        joint_names: the names of the arrays ``read`` returns and ``send`` takes.
        period: 1 / rate [s]. command_kind: ``kind``.
        compensates_gravity: False (the plant's gravity acts; the law's model keeps it).
    """

    name = "fake arm"
    compensates_gravity = False

    def __init__(self, robot, kind: str = "torque", rate: float = 1000.0, q0=None, plant=None,
                 joint_names=None, clock0: float = 1000.0):
        self.robot = robot
        self.kind = kind
        self.period = 1.0 / float(rate)
        self.plant = plant or make_plant(robot, kind)
        if self.plant.kind != kind:
            raise InputError(f"plant kind {self.plant.kind!r} is not the driver's {kind!r}")
        names = joint_names or [*reversed(robot.joint_names), *robot.locked_joints]
        self.joint_names = list(names)
        self._map = JointMap(robot, self.joint_names)
        q0 = robot.neutral() if q0 is None else np.asarray(q0, dtype=float)
        self.plant.reset(q0.copy(), np.zeros(robot.nv))
        self.time = float(clock0)
        self.sent = 0
        self.stopped = False

    @property
    def command_kind(self) -> str:
        """"torque" or "velocity" (the driver's ``kind``)."""
        return self.kind

    def stop(self) -> None:
        """Stop the arm: later ``read``/``send`` raise DriverClosed (idempotent)."""
        self.stopped = True

    def read(self) -> tuple[float, np.ndarray, np.ndarray]:
        """``(t [s], positions [rad], velocities [rad/s])`` in the driver's joint order."""
        if self.stopped:
            raise DriverClosed(self.name)
        p = self.plant
        return self.time, self._map.from_configuration(p.q), self._map.to_driver(p.dq)

    def send(self, command) -> None:
        """Apply ``command`` (driver order: N m or rad/s; extra joints ignored) for one
        period, then return (a real driver returns at once and ``read`` waits)."""
        if self.stopped:
            raise DriverClosed(self.name)
        cmd = np.asarray(command, dtype=float)
        if cmd.shape != (len(self.joint_names),):
            raise InputError(f"send: expected {len(self.joint_names)} values (one per driver "
                             f"joint {self.joint_names}), got shape {cmd.shape}")
        self.plant.hold(self._map.velocity(cmd))  # the model joints, model order
        self.plant.advance(self.period)
        self.time += self.period
        self.sent += 1

    @property
    def true_configuration(self) -> np.ndarray:
        """The plant's configuration (nq,) (what a real arm's encoders give)."""
        return self.plant.q


class FakeTracker:
    """A marker tracker watching the fake driver's arm through the TRUE camera.

    Args:
        driver: the :class:`FakeDriver`; camera: the TRUE camera.
        rate [Hz], latency_frames, noise_px [px], drop (fraction of lost frames), seed:
            see :class:`~visadapt.runtime.frames.CameraFrames`; or ``frames``: another sensor with
            that interface (e.g. :class:`visadapt.vision.MarkerCamera`).
    """

    def __init__(self, driver: FakeDriver, camera, rate: float = 30.0, latency_frames: int = 1,
                 noise_px: float = 0.0, drop: float = 0.0, seed: int = 0, frames=None):
        self.driver = driver
        self.camera = camera
        self.frames = frames or CameraFrames(rate, latency_frames, noise_px, drop, seed)
        self.frames.reset()
        self.measure = FeatureMeasurement(driver.robot, camera)

    def poll(self) -> tuple[np.ndarray | None, float | None]:
        """``(x (2N,) [px] or None, capture time [s])``: the frame finished since the last
        poll (NaN where the feature was lost), or ``(None, None)``."""
        p = self.driver.plant
        x, dx, _ = self.measure(p.q, p.dq)
        xm, _, t_cap = self.frames(self.driver.time, p.q, p.dq, x, dx)
        return xm, t_cap

    def truth(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(x [px], dx [px/s], z [m])``: the arm's TRUE image and depths now (no noise, no
        latency; a real tracker has none). ``servo.log.truth(*tracker.truth())`` after an
        update makes the log's summary judge the true image (``judged_on``)."""
        p = self.driver.plant
        return self.measure(p.q, p.dq)

    def wait(self) -> tuple[np.ndarray, float]:
        """The first frame (blocks on a real camera)."""
        x, t = self.poll()
        if x is None:
            raise InputError("tracker: no first frame")
        return x, t
