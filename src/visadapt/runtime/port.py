"""The control phase: every call the closed loop makes to the controller, in one place.

Both loops read a controller only through :class:`ControllerPort`: its command kind and
name, its initial state and the start, one pure control step per control instant (or RK4
stage) on the state the loop threads, and the split of the recorded estimates into
``(a_d, a_z, a_zperp)`` for the result. A change of the controller protocol is made here.
"""

from __future__ import annotations

import numpy as np

from ..errors import RuntimeFault, ShapeError
from ..laws.state import ControllerState, Measurement, Reference
from .guard import Abort

__all__ = ["ControllerPort"]


class ControllerPort:
    """The loops' side of the controller protocol (see :mod:`visadapt.laws.controller`).

    The loop threads the law's :class:`~visadapt.laws.state.ControllerState` (the estimates
    live there, nowhere else): :meth:`initial_state`, :meth:`begin` at the first control
    instant, :meth:`control` each instant; it integrates the rates itself
    (``state.advance(rates, dt)``).

    Args:
        controller: a law with the state interface (``initial_state()``,
            ``begin(t, *, q, x, x_d, state)``, pure ``step(state, measurement, reference)``
            and ``step_unchecked``, ``split_estimates(v)``, ``estimate_slices()``, ``name``,
            ``command_kind``: :class:`~visadapt.laws.controller.Controller` and the
            baselines), or an object of the keyword protocol (``estimates``,
            ``set_estimates(v)``, ``step(t, *, q, dq, x, dx, x_d, dx_d, ddx_d)``, optionally
            ``start(t, *, q, x, x_d)``): the port then hands it the state's estimates before
            each step (its own copy; an adapter for controllers written outside visadapt).
        nv: joint velocity size (the command's).
    """

    def __init__(self, controller, nv: int):
        self.controller = controller
        self.nv = nv
        self.kind = getattr(controller, "command_kind", None)
        self.name = getattr(controller, "name", type(controller).__name__)
        self.pure = callable(getattr(controller, "initial_state", None))
        if self.pure:
            self.step_unchecked = self._pure_step
        else:
            self.step_unchecked = self._keyword_step
        self.n_estimates = 0

    def _pure_step(self, state, t, q, dq, x, dx, x_d, dx_d, ddx_d):
        return self.controller.step_unchecked(state, Measurement(t, q, dq, x, dx),
                                              Reference(x_d, dx_d, ddx_d))

    def _keyword_step(self, state, t, q, dq, x, dx, x_d, dx_d, ddx_d):
        ctrl = self.controller
        ctrl.set_estimates(state.estimates)
        return ctrl.step(t, q=q, dq=dq, x=x, dx=dx, x_d=x_d, dx_d=dx_d, ddx_d=ddx_d)

    def initial_state(self) -> ControllerState:
        """The law's state before the start (its initial estimates, flat)."""
        if self.pure:
            state = self.controller.initial_state()
        else:
            est0 = np.array(self.controller.estimates, dtype=float).ravel()
            self.controller.set_estimates(est0.copy())  # (validates them)
            est0.flags.writeable = False
            state = ControllerState(est0)
        self.n_estimates = state.estimates.size
        return state

    def begin(self, state: ControllerState, t: float, q, x, x_d) -> ControllerState:
        """The state started at time ``t`` [s] on the measured configuration ``q``, image
        ``x`` and the target ``x_d`` [px] (the first control instant and its measurement).

        Raises:
            Abort: the law's start raised a RuntimeFault or a ``LinAlgError``."""
        try:
            if self.pure:
                return self.controller.begin(t, q=q, x=x, x_d=x_d, state=state)
            if callable(getattr(self.controller, "start", None)):
                self.controller.start(t, q=q, x=x, x_d=x_d)
        except (RuntimeFault, np.linalg.LinAlgError) as exc:
            raise Abort(f"controller {type(exc).__name__}: {exc}") from None
        return state._replace(t0=float(t), started=True)

    def finish(self, state: ControllerState) -> None:
        """Leave the run's final estimates in the controller object's own copy (its
        keyword-form API: ``controller.estimates`` after a run)."""
        setter = getattr(self.controller, "set_estimates", None)
        if setter is not None and np.isfinite(state.estimates).all():
            setter(np.array(state.estimates))

    def control(self, state, t, q, dq, x, dx, x_d, dx_d, ddx_d):
        """One control step at time ``t`` [s] on ``state``: joint state q [rad], dq [rad/s],
        measured image x [px], dx [px/s], target x_d, dx_d, ddx_d [px, px/s, px/s^2].

        Returns:
            ``(result, command (nv,), rates (n_estimates,))``: the controller's
            ``StepResult`` and its command [N m or rad/s] and estimate rates as float arrays.

        Raises:
            Abort: the controller raised a :class:`~visadapt.errors.RuntimeFault` or a
                ``LinAlgError``.
            ShapeError: a command or rates of the wrong size.
        """
        try:
            res = self.step_unchecked(state, t, q, dq, x, dx, x_d, dx_d, ddx_d)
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
