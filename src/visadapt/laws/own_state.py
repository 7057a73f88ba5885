"""The keyword form of a controller: :meth:`Controller.step <visadapt.laws.controller.Controller.step>`
on the object's own copy of its state, for a quick try.

``ctrl.start(t, q=, x=, x_d=)``, ``ctrl.step(t, q=, dq=, x=, dx=, x_d=, dx_d=, ddx_d=)`` and
``ctrl.set_estimates(...)`` keep one :class:`~visadapt.laws.state.ControllerState` in the
object (:attr:`OwnState.state`) and step on it; the loops never use this form (they thread
the state as a value). Convenience only: nothing here touches the law or the proof.
"""

from __future__ import annotations

import numpy as np

from .state import ControllerState, Measurement, Reference

__all__ = ["OwnState"]

_KEYWORDS = frozenset(("q", "dq", "x", "dx", "x_d", "dx_d", "ddx_d"))


class OwnState:
    """The object's own state and the keyword form (module docstring); mixed into
    :class:`~visadapt.laws.controller.Controller`, which provides ``initial_state``,
    ``begin``, ``step`` and the estimate slices."""

    @property
    def state(self) -> ControllerState:
        """The state the keyword form of :meth:`step` uses (:meth:`start`, :meth:`reset`,
        :meth:`set_estimates` replace it)."""
        return self._state

    @property
    def estimates(self) -> np.ndarray:
        """All estimates, stacked [a_d_hat, a_z_hat, a_zperp_hat] (a copy)."""
        return np.array(self._state.estimates)

    def set_estimates(self, value) -> None:
        """Replace the estimates (same layout as :attr:`estimates`).

        Raises:
            ShapeError, NonFiniteInput: wrong size or non-finite values."""
        self._state = self._state.with_estimates(value)

    def estimate_slices(self) -> tuple[slice, slice, slice]:
        """Where a_d_hat, a_z_hat, a_zperp_hat sit in :attr:`estimates` (a_d_hat's slice is
        empty for eq. 39)."""
        return self._sl_d, self._sl_z, self._sl_perp

    def split_estimates(self, value=None):
        """(a_d_hat or None, a_z_hat, a_zperp_hat) of ``value`` (default: current)."""
        v = self._state.estimates if value is None else np.asarray(value, dtype=float)
        a_d = v[self._sl_d] if self.uses_dynamics else None
        return a_d, v[self._sl_z], v[self._sl_perp]

    def reset(self) -> None:
        """Back to the initial estimates, not started."""
        self._state = self.initial_state()

    @property
    def started(self) -> bool:
        """Whether :meth:`step` may run (always in paper mode)."""
        return self._state.started

    @property
    def start_time(self) -> float:
        """t0 of :meth:`start` [s] (0 until started)."""
        return self._state.t0

    @property
    def thresholds(self) -> tuple[float, float] | None:
        """Robust mode's (damping, rank-guard) thresholds on sigma_min(J*^) [px m/rad]."""
        return self._state.thresholds

    @property
    def rank_loss_sigma(self) -> float | None:
        """sigma_min(J*^) below which damping means rank loss since the start [px m/rad]
        (:meth:`Robustness.rank_loss_threshold`; None in paper mode or before the start)."""
        return self._state.rank_loss

    def start(self, t: float = 0.0, *, q, x, x_d) -> None:
        """:meth:`begin` on :attr:`state`, kept as the new :attr:`state`."""
        self._state = self.begin(t, q=q, x=x, x_d=x_d, state=self._state)

    def _keyword_step(self, t, measurement, reference, keywords):
        """The keyword form of :meth:`step`, on :attr:`state`."""
        if t is None and "t" in keywords:
            keywords = dict(keywords)
            t = keywords.pop("t")
        if (t is None or measurement is not None or reference is not None
                or keywords.keys() != _KEYWORDS):
            raise TypeError("step(state, measurement, reference) or step(t, *, q, dq, x, dx, "
                            "x_d, dx_d, ddx_d)")
        k = keywords
        return self.step(self._state, Measurement(t, k["q"], k["dq"], k["x"], k["dx"]),
                         Reference(k["x_d"], k["dx_d"], k["ddx_d"]))
