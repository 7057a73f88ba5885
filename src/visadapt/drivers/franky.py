"""A Franka arm (FR3, Panda) through franky (pip ``franky-control``, extra ``franka``).

:class:`FrankyDriver` is a :class:`~visadapt.drivers.protocol.Driver`:

* ``read()`` blocks until the robot's next 1 kHz state (its clock: ``RobotState.time``, in
  seconds since the robot's controller started; not the wall clock, not the camera's) and
  returns the 7 arm joints (``fr3_joint1`` .. ``fr3_joint7``).
* ``send(command)`` streams the command. The motion starts on the first ``send``, so build
  and :meth:`~visadapt.servo.ServoLoop.start` the servo loop BEFORE it: the torque motion's
  watchdog ends the motion when no torque arrives for ``signal_timeout`` (50 ms).
  ``"torque"`` mode: a ``SimpleTorqueMotion`` (``set_torque`` each tick; libfranka adds
  gravity, so ``compensates_gravity`` is True). ``"velocity"`` mode: franky 2.0 has no
  streaming joint-velocity motion, so a ``JointImpedanceTrackingMotion`` tracks the
  reference ``q_ref += v T`` with ``dq_ref = v`` (``q_ref`` kept within ``max_lead`` of the
  measured ``q``).
* franky reports a dead motion only through ``poll_motion()``: ``set_torque`` on a motion
  that a reflex or the watchdog ended is silently ignored. Every ``read`` and ``send`` polls
  the motion and raises :class:`~visadapt.drivers.protocol.RobotFault` with franky's reason
  instead; after a fault nothing more is sent.
* ``stop()`` ends the motion (``robot.stop()``, then waits for it); idempotent, never raises;
  runs on leaving a ``with`` block however it is left.
* Scheduling: libfranka raises its control threads to ``SCHED_FIFO`` priority 99 whenever it
  is allowed to (as root, or with an rtprio limit), even under ``RealtimeConfig.Ignore``. On
  a machine that also runs the camera, the servo loop and (with franky-sim) the simulator,
  two such threads starve everything else of the CPU. With ``realtime=False`` the driver
  puts the process's real-time threads back to ``SCHED_OTHER`` when it connects and during
  the motion's first 100 ms (Linux); ``realtime=True`` keeps libfranka's priorities and
  enforces its check (the robot's PC with a real-time kernel).
* The thread that connects is one of them: franky's ``Robot(...)`` raises the CALLING thread
  (the user's, which runs the servo loop) to ``SCHED_FIFO`` 99. Left so, it outlives the
  driver: a thread busy in Python at that priority keeps the interpreter lock from the
  camera's capture thread, which then delivers a frame every few hundred milliseconds (the
  supervisor stops the arm: tracker lost). The driver gives that thread its own policy back
  as it connects (``realtime=False``) and, in every mode, when it stops.
"""

from __future__ import annotations

import math
import os
import threading
import time

import numpy as np

from ..errors import InputError, ShapeError
from .protocol import CannotConnect, DriverBase, DriverClosed, RobotFault

__all__ = ["FrankyDriver", "FR3_JOINTS", "FRANKA_TORQUE_RATE", "WAITS", "normal_priority_threads"]

#: ``read``'s ways to wait for the next state: the sleep between polls [s] (0: the
#: interpreter lock released and taken back at once, the thread stays on its core)
WAITS = {"sleep": 5e-5, "spin": 0.0}

FR3_JOINTS = [f"fr3_joint{i}" for i in range(1, 8)]
#: libfranka's torque rate limit [N m/s] (1 N m per 1 ms cycle)
FRANKA_TORQUE_RATE = 1000.0


def normal_priority_threads() -> int:
    """Put every thread of this process that runs under a real-time policy (``SCHED_FIFO``,
    ``SCHED_RR``) back to ``SCHED_OTHER``; returns how many it moved (0 where Linux's
    ``/proc/self/task`` or the scheduler calls are missing)."""
    if not (hasattr(os, "sched_getscheduler") and os.path.isdir("/proc/self/task")):
        return 0
    moved = 0
    for name in os.listdir("/proc/self/task"):
        try:
            tid = int(name)
            if os.sched_getscheduler(tid) in (os.SCHED_FIFO, os.SCHED_RR):
                os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
                moved += 1
        except (OSError, ValueError):  # the thread ended meanwhile, or not ours to change
            continue
    return moved


def _scheduling():
    """``(thread id, policy, priority)`` of the calling thread, or None (not Linux)."""
    if not hasattr(os, "sched_getscheduler"):
        return None
    try:
        return threading.get_native_id(), os.sched_getscheduler(0), os.sched_getparam(0).sched_priority
    except OSError:
        return None


def _restore_scheduling(saved) -> None:
    """Give the thread of ``saved`` (:func:`_scheduling`) its policy back if it changed."""
    if saved is None:
        return
    tid, policy, priority = saved
    try:
        if (os.sched_getscheduler(tid), os.sched_getparam(tid).sched_priority) != (policy, priority):
            os.sched_setscheduler(tid, policy, os.sched_param(priority))
    except OSError:  # the thread ended, or the change is not ours to make
        pass


def _franky():
    try:
        import franky
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise InputError("the franky driver needs franky: pip install 'visadapt[franka]'"
                         ) from exc
    return franky


class FrankyDriver(DriverBase):
    """A Franka arm behind franky (module docstring).

    Args:
        host: the robot's (FCI) address, e.g. "172.16.0.2", or franky-sim's loopback one.
        mode: "torque" (N m, gravity compensated by the robot) or "velocity" (rad/s).
        realtime: enforce libfranka's real-time check and keep its real-time thread
            priorities (True on the robot's PC with a real-time kernel); False (a simulator,
            a desktop): its threads run at normal priority (module docstring), unless
            ``normal_priority=False`` keeps the priorities libfranka gave them.
        signal_timeout: the torque motion's watchdog [s] (franky's default 50 ms).
        state_timeout: ``read`` raises RobotFault when no new state arrives for this [s].
        max_lead: velocity mode: the largest reference lead over the measured q [rad].
        robot: an existing ``franky.Robot`` (then ``host`` only names it in messages).
        wait: how ``read`` waits for the next state: ``"sleep"`` (default) polls every
            50 µs asleep, handing the core to other work; ``"spin"`` polls without sleeping,
            releasing the interpreter lock between polls (``time.sleep(0)``: the camera's
            and a simulator's threads still run), so the core and its caches stay the
            loop's (the update after it runs faster: ``docs/on_robot.md``, the loop's
            core); it keeps one core busy.
    """

    period = 0.001
    compensates_gravity = True
    torque_rate = FRANKA_TORQUE_RATE  # [N m/s], libfranka's limit (the supervisor keeps to it)

    def __init__(self, host: str, mode: str = "torque", *, realtime: bool = False,
                 signal_timeout: float = 0.05, state_timeout: float = 0.5,
                 max_lead: float = 0.05, robot=None, normal_priority: bool = True,
                 wait: str = "sleep"):
        if mode not in ("torque", "velocity"):
            raise InputError(f"franky driver mode {mode!r}: valid are 'torque', 'velocity'")
        if wait not in WAITS:
            raise InputError(f"franky driver wait {wait!r}: valid are "
                             + ", ".join(repr(w) for w in WAITS))
        self.wait, self._poll = wait, WAITS[wait]
        self.franky = fr = _franky()
        self.name = f"Franka at {host}"
        self.command_kind = mode
        self.joint_names = list(FR3_JOINTS)
        self.signal_timeout, self.state_timeout = float(signal_timeout), float(state_timeout)
        self.max_lead = float(max_lead)
        self.realtime = bool(realtime)
        self.normal_priority = bool(normal_priority) and not self.realtime
        self._caller = _scheduling()  # (franky raises the connecting thread: given back)
        try:
            rt = fr.RealtimeConfig.Enforce if realtime else fr.RealtimeConfig.Ignore
            self.robot = robot if robot is not None else fr.Robot(host, realtime_config=rt)
            self.robot.recover_from_errors()
        except Exception as exc:  # franky's exceptions are not one class
            _restore_scheduling(self._caller)
            raise CannotConnect(self.name, f"{type(exc).__name__}: {exc}") from None
        if self.normal_priority:
            _restore_scheduling(self._caller)
        self.motion = None
        self._fault: str | None = None
        self._closed = False
        self._t_last = -math.inf
        self._q = np.zeros(7)
        self._q_ref = None
        self.sent = 0

    # -- faults ------------------------------------------------------------------------------
    def _check(self) -> None:
        if self._closed:
            raise DriverClosed(self.name)
        if self._fault is not None:
            raise RobotFault(self.name, self._fault)
        if self.motion is None:
            return
        try:
            finished = self.robot.poll_motion()
        except Exception as exc:
            finished, why = True, f"{type(exc).__name__}: {exc}"
        else:
            why = "the motion ended by itself"
        if finished:
            self._fault, self.motion = why, None
            raise RobotFault(self.name, why)

    # -- the protocol --------------------------------------------------------------------------
    def read(self) -> tuple[float, np.ndarray, np.ndarray]:
        """``(t [s] robot clock, q (7,) [rad], dq (7,) [rad/s])`` of the next state."""
        self._check()
        deadline = time.monotonic() + self.state_timeout
        while True:
            s = self.robot.state
            t = s.time.to_sec()
            if t > self._t_last:
                break
            if time.monotonic() > deadline:
                self._fault = f"no robot state for {self.state_timeout:g} s"
                raise RobotFault(self.name, self._fault)
            time.sleep(self._poll)
        self._t_last = t
        self._q = np.array(s.q, dtype=float)
        return t, self._q.copy(), np.array(s.dq, dtype=float)

    def send(self, command) -> None:
        """Stream one command (7,) [N m or rad/s]; starts the motion on the first call."""
        self._check()
        cmd = np.asarray(command, dtype=float)
        if cmd.shape != (7,):
            raise ShapeError("command (one per joint of " + ", ".join(self.joint_names) + ")",
                             (7,), cmd.shape)
        if not np.isfinite(cmd).all():
            self.stop()
            raise RobotFault(self.name, f"non-finite command {cmd.tolist()} (stopped)")
        try:
            if self.motion is None:
                self._start(cmd)
            elif self.command_kind == "torque":
                self.motion.set_torque(cmd)
            else:
                self._track(cmd)
        except RobotFault:
            raise
        except Exception as exc:
            self._fault = f"{type(exc).__name__}: {exc}"
            self.stop()
            raise RobotFault(self.name, self._fault) from None
        self.sent += 1
        if self.normal_priority and self.sent <= 100 and self.sent % 5 == 1:
            normal_priority_threads()  # libfranka's threads raise their priority as they start

    def _start(self, cmd: np.ndarray) -> None:
        fr = self.franky
        if self.command_kind == "torque":
            self.motion = fr.SimpleTorqueMotion(initial_torque=cmd,
                                                signal_timeout=self.signal_timeout)
        else:
            self._q_ref = self._q.copy()
            self.motion = fr.JointImpedanceTrackingMotion()
            self._track(cmd)
        self.robot.move(self.motion, asynchronous=True)

    def _track(self, v: np.ndarray) -> None:
        q_ref = self._q_ref + v * self.period
        np.clip(q_ref, self._q - self.max_lead, self._q + self.max_lead, out=q_ref)
        self._q_ref = q_ref
        self.motion.set_reference(self.franky.JointReference(q=q_ref, dq=v))

    def stop(self) -> None:
        """End the motion and wait for it (at most 1 s); idempotent, never raises."""
        if self._closed:
            return
        self._closed = True
        motion, self.motion = self.motion, None
        if motion is not None:
            try:
                self.robot.stop()
                self.robot.join_motion(timeout=1.0)
            except Exception:  # the motion may already be dead: stopping is what matters
                pass
        self.robot = None  # closes the connection (libfranka allows one client)
        _restore_scheduling(self._caller)
