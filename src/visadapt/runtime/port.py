"""The control phase: every call the closed loop makes to the controller, in one place.

The simulator reads a controller only through :class:`ControllerPort`: its command kind and
name, its estimates (read once at the start, written after each update), one control step per
control instant (or RK4 stage), and the split of the recorded estimates into
``(a_d, a_z, a_zperp)`` for the result. A change of the controller protocol is made here.
"""

from __future__ import annotations

import numpy as np

from ..errors import RuntimeFault, ShapeError
from .guard import Abort

__all__ = ["ControllerPort"]


class ControllerPort:
    """The simulator's side of the controller protocol (see :mod:`visadapt.laws.controller`).

    Args:
        controller: object with ``command_kind`` ("torque" / "velocity"), ``name``,
            ``estimates``, ``set_estimates(v)``, ``split_estimates(v)`` and
            ``step(t, *, q, dq, x, dx, x_d, dx_d, ddx_d) -> StepResult``; optionally
            ``start(t, *, q, x, x_d)`` (called once, at the first control instant, with its
            measurement), ``estimate_slices()`` and the unchecked ``_step_trusted`` /
            ``_set_estimates_trusted`` (used when offered: the loop guarantees float arrays
            of the right shapes, a finite state and estimates, and points in front of the
            camera).
        nv: joint velocity size (the command's).
    """

    def __init__(self, controller, nv: int):
        self.controller = controller
        self.nv = nv
        self.kind = getattr(controller, "command_kind", None)
        self.name = getattr(controller, "name", type(controller).__name__)
        trusted = getattr(controller, "_step_trusted", None)
        self._step = trusted or (lambda t, q, dq, x, dx, x_d, dx_d, ddx_d: controller.step(
            t, q=q, dq=dq, x=x, dx=dx, x_d=x_d, dx_d=dx_d, ddx_d=ddx_d))
        self._unstarted = callable(getattr(controller, "start", None))
        self._set = (getattr(controller, "_set_estimates_trusted", None)
                     or controller.set_estimates)
        #: the step without the port's checks (a caller that checked one step's output
        #: types and sizes with :meth:`control` and catches the controller's faults)
        self.step_unchecked = self._step
        self.set_estimates = self._set  # (the method below, one call less in the loops)
        self.n_estimates = 0

    def start(self) -> np.ndarray:
        """Read the initial estimates (flat, copied) and write them back through the public
        setter (which validates them)."""
        est0 = np.array(self.controller.estimates, dtype=float).ravel()
        self.n_estimates = est0.size
        self.controller.set_estimates(est0.copy())
        return est0

    def begin(self, t: float, q, x, x_d) -> None:
        """Start the controller now, at time ``t`` [s] with the measured configuration ``q``
        and image ``x`` and the target ``x_d`` [px] (instead of at the first control step);
        a controller without ``start`` needs none."""
        if self._unstarted:
            self.controller.start(t, q=q, x=x, x_d=x_d)
            self._unstarted = False

    def set_estimates(self, estimates: np.ndarray) -> None:
        """Give the controller its (integrated) estimates."""
        self._set(estimates)

    def control(self, t, q, dq, x, dx, x_d, dx_d, ddx_d):
        """One control step at time ``t`` [s]: joint state q [rad], dq [rad/s], measured image
        x [px], dx [px/s], target x_d, dx_d, ddx_d [px, px/s, px/s^2].

        Returns:
            ``(result, command (nv,), rates (n_estimates,))``: the controller's
            ``StepResult`` and its command [N m or rad/s] and estimate rates as float arrays.

        Raises:
            Abort: the controller raised a :class:`~visadapt.errors.RuntimeFault` or a
                ``LinAlgError``.
            ShapeError: a command or rates of the wrong size.
        """
        try:
            if self._unstarted:  # the start is the first control instant and its measurement
                self.controller.start(t, q=q, x=x, x_d=x_d)
                self._unstarted = False
            res = self._step(t, q, dq, x, dx, x_d, dx_d, ddx_d)
        except (RuntimeFault, np.linalg.LinAlgError) as exc:
            raise Abort(f"controller {type(exc).__name__}: {exc}") from None
        cmd = np.asarray(res.command, dtype=float)
        rates = np.asarray(res.rates, dtype=float)
        if cmd.shape != (self.nv,):
            raise ShapeError("controller command", (self.nv,), cmd.shape)
        if rates.shape != (self.n_estimates,):
            raise ShapeError("controller rates", (self.n_estimates,), rates.shape)
        return res, cmd, rates

    def split_history(self, est0: np.ndarray, history: np.ndarray):
        """Split recorded estimates ``(n, n_estimates)`` by the controller's layout.

        Returns:
            ``(sizes, (a_d, a_z, a_zperp))``: the part sizes at ``est0`` and one
            ``(n, size)`` array per part (``(n, 0)`` for a part the controller lacks).
        """
        n = history.shape[0]
        split = self.controller.split_estimates
        sizes = [0 if p is None else np.asarray(p).size for p in split(est0)]
        columns = getattr(self.controller, "estimate_slices", None)
        columns = columns() if callable(columns) else None
        parts = [] if (columns is not None or not n) else [split(e) for e in history]

        def stack(i):
            if sizes[i] == 0:
                return np.zeros((n, 0))
            if columns is not None:  # the split is a fixed set of columns: one slice
                return np.array(history[:, columns[i]], dtype=float).reshape(n, -1)
            return np.array([np.asarray(p[i], dtype=float).ravel() for p in parts]).reshape(n, -1)

        return sizes, (stack(0), stack(1), stack(2))
