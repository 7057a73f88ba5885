"""What visadapt needs from a robot: the :class:`Driver` protocol.

A driver is the only code that talks to an arm. It gives the joint state on the ROBOT's
clock, takes one command per control period, says what it takes (torque [N m] or joint
velocity [rad/s]) and whether the robot already compensates gravity (libfranka does: a
torque sent to a Franka is added to the robot's own gravity torque), and stops the arm
whatever happens: use it as a context manager, and :meth:`Driver.stop` runs on exit, on an
exception and on Ctrl+C.

Any arm fits by writing a class with these members (duck typing; :func:`check_driver`
verifies them). The pattern (``my_sdk`` stands for the vendor's client)::

    class MyArm(DriverBase):
        command_kind, compensates_gravity, period = "velocity", False, 0.002

        def __init__(self, host):
            self.client = my_sdk.connect(host)
            self.joint_names = self.client.joint_names()

        def read(self):                  # blocks until the next control cycle
            s = self.client.state()
            self.raise_if_faulted(s.error)
            return s.time, np.array(s.q), np.array(s.dq)

        def send(self, command):          # one value per joint, in joint_names' order
            self.client.command_velocity(command)

        def stop(self):                   # idempotent; never raises
            self.client.stop()

``read`` must block in the vendor's client (a socket read, a condition wait, ``time.sleep``
until the cycle): never wait in a Python busy loop that keeps the interpreter's lock. Such a
loop holds the lock, and the camera's capture thread (:mod:`visadapt.vision.capture`) then
gets no time: frames arrive late or not at all, and the tracker-lost watchdog stops the arm.
A poll that spins to keep its core must release the lock between polls (``time.sleep(0)``,
as :class:`~visadapt.drivers.franky.FrankyDriver` with ``wait="spin"``).

Errors the robot reports (a watchdog, a reflex, a lost connection) surface as
:class:`RobotFault` on the next ``read`` or ``send``: never as a silently ignored command.
"""

from __future__ import annotations

import math
from typing import Protocol, runtime_checkable

import numpy as np

from ..errors import InputError, RuntimeFault

__all__ = ["Driver", "DriverBase", "RobotFault", "CannotConnect", "DriverClosed", "UnsupportedCommand",
           "check_driver", "COMMAND_KINDS"]

#: the command kinds a driver may take: joint torques [N m], joint velocities [rad/s]
COMMAND_KINDS = ("torque", "velocity")


class RobotFault(RuntimeFault):
    """The robot stopped itself or refused a command (watchdog, reflex, connection): the
    motion is over; read the reason, fix the cause, then build a new driver."""

    def __init__(self, robot: str, reason: str):
        self.robot, self.reason = robot, reason
        super().__init__(f"{robot}: {reason} (the arm has stopped; nothing more is sent)")


class CannotConnect(RuntimeFault):
    """The robot cannot be reached or refused the connection (nothing was moved)."""

    def __init__(self, robot: str, reason: str):
        self.robot, self.reason = robot, reason
        super().__init__(f"{robot}: cannot connect: {reason} (check the address, the network "
                         "and that the robot accepts external control)")


class DriverClosed(RuntimeFault):
    """``read`` or ``send`` after :meth:`Driver.stop`."""

    def __init__(self, robot: str):
        super().__init__(f"{robot}: the driver is stopped (build a new one to move again)")


class UnsupportedCommand(InputError):
    """A law whose command kind the driver does not take."""

    def __init__(self, law_kind: str, driver_kind: str, driver: str):
        super().__init__(f"the law commands joint {law_kind} but {driver} takes joint "
                         f"{driver_kind} (choose a {driver_kind} law, or the driver's "
                         f"{law_kind} mode if it has one)")


@runtime_checkable
class Driver(Protocol):
    """The interface of a robot (module docstring).

    Attributes:
        joint_names: the names of the arrays ``read`` returns and ``send`` takes, in order.
        period: the control period [s] (``read`` returns once per period).
        command_kind: "torque" [N m] or "velocity" [rad/s].
        compensates_gravity: True when the robot adds its own gravity torque to what it is
            sent (the law's model must then have no gravity).
    """

    joint_names: list[str]
    period: float
    command_kind: str
    compensates_gravity: bool

    def read(self) -> tuple[float, np.ndarray, np.ndarray]:
        """``(t [s] on the robot's clock, q [rad], dq [rad/s])``, driver joint order."""

    def send(self, command) -> None:
        """Command one value per driver joint (N m or rad/s, ``command_kind``)."""

    def stop(self) -> None:
        """Stop the arm (zero velocity / end the torque motion). Idempotent, never raises."""


class DriverBase:
    """Context-manager plumbing for a driver: ``with driver:`` stops it on every exit."""

    name = "robot"

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        self.stop()
        return False


def check_driver(driver) -> None:
    """Refuse an object that is not a usable :class:`Driver` (one line naming what is
    missing or invalid)."""
    missing = [m for m in ("read", "send", "stop", "joint_names", "period", "command_kind",
                           "compensates_gravity") if not hasattr(driver, m)]
    if missing:
        raise InputError(f"driver {type(driver).__name__} lacks {', '.join(missing)} (a driver "
                         "has read(), send(command), stop(), joint_names, period, "
                         "command_kind and compensates_gravity)")
    if driver.command_kind not in COMMAND_KINDS:
        raise InputError(f"driver command_kind {driver.command_kind!r}: valid are "
                         + ", ".join(map(repr, COMMAND_KINDS)))
    period = driver.period
    if not (isinstance(period, (int, float)) and math.isfinite(period) and period > 0):
        raise InputError(f"driver period {period!r}: a positive number of seconds")
    names = list(driver.joint_names)
    if not names or len(set(names)) != len(names):
        raise InputError(f"driver joint_names {names!r}: distinct names, at least one")
