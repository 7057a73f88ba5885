"""Many Pinocchio torque plants of one arm advanced together over a control period.

The plants of a batch (:mod:`visadapt.sim.batch`) each hold their own torque; this module
advances them with the RK4 of :func:`~visadapt.sim.integrators.rk4_held_torque`, by one of two
engines:

* ``"exact"``: each plant by its own :meth:`~visadapt.sim.plant.TorquePlant.advance` (its
  :class:`~visadapt.sim.integrators.HeldTorqueRK4`, ``pinocchio.aba`` per stage): every
  start's state is bit-identical to its single run. Per start this is cheaper than stacking
  the starts for one compiled stage over all rows: the ABA calls are per start either way,
  and the stacked rows cost a copy per call.
* ``"pool"``: the states stacked one start per row, each RK4 stage one call of the compiled
  stage kernel over all rows (:func:`~visadapt.sim.integrators.rk4_stage_rows`, the single
  run's :func:`_rk4_stage` row by row) and the four accelerations of a step from
  ``pinocchio.abaInParallel`` over a ``ModelPool`` (``threads`` OpenMP threads), one call for
  all starts. It evaluates the articulated-body algorithm in the world frame (the single run
  uses the local-frame variant), so accelerations differ by rounding (measured ~2e-11
  rad/s^2 on the Panda) and a start agrees with its single run to rounding, not bit for bit.

Only plants this integrates exactly as their own :meth:`~visadapt.sim.plant.TorquePlant.advance`
would are batched (:func:`batchable`: a :class:`~visadapt.sim.plant.TorquePlant` of a
vector-space model with the compiled kernels available); any other plant advances alone.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .._numerics.jit import compiled, numba_available
from ..errors import InputError
from .plant import TorquePlant

__all__ = ["ENGINES", "TorqueBatch", "batchable"]

#: the ABA engines of a batch
ENGINES = ("exact", "pool")


def batchable(plant) -> bool:
    """Whether ``plant`` advances in a :class:`TorqueBatch` exactly as it would alone."""
    return (type(plant) is TorquePlant and plant.vector_space and numba_available())


class TorqueBatch:
    """The torque plants ``plants`` (all :func:`batchable`, one model size nv) advanced together.

    Args:
        plants: the plants, in the batch's order.
        engine: ``"exact"`` or ``"pool"`` (module doc).
        threads: OpenMP threads of the ``"pool"`` engine (>= 1).

    Raises:
        InputError: an unknown engine, a thread count below 1, or plants of different sizes
            (or, for ``"pool"``, of different models).
    """

    def __init__(self, plants, engine: str = "exact", threads: int = 1):
        if engine not in ENGINES:
            raise InputError(f"batch engine must be one of {ENGINES}, got {engine!r}")
        if isinstance(threads, bool) or not isinstance(threads, int | np.integer) or threads < 1:
            raise InputError(f"batch threads must be an integer >= 1, got {threads!r}")
        self.plants = list(plants)
        self.engine = engine
        self.threads = int(threads)
        self.nv = self.plants[0].model.nv if self.plants else 0
        for p in self.plants:
            if p.model.nv != self.nv or p.model.nq != self.nv:
                raise InputError(f"a batch's torque plants must share one arm: nv {p.model.nv} "
                                 f"differs from {self.nv}")
        self._pool = None
        if engine == "pool" and self.plants:
            first = self.plants[0].model
            if any(p.model != first for p in self.plants[1:]):
                raise InputError("the 'pool' engine needs one true arm for all starts (one "
                                 "ModelPool); use engine='exact' for different arms")
            self._pool = pin.ModelPool(first, max(self.threads, 1))

    def advance(self, members, period: float) -> None:
        """Advance the plants at indices ``members`` (into :attr:`plants`) over ``period`` [s]
        under their held torques; each plant's ``q`` and ``dq`` become new arrays."""
        if not members:
            return
        plants = [self.plants[i] for i in members]
        n_steps = plants[0].substeps(period)
        h = plants[0].step
        for p in plants[1:]:
            if p.substeps(period) != n_steps or p.step != h:
                raise InputError("a batch's torque plants must share one integrator step")
        if self.engine == "exact":
            for p in plants:
                p.advance(period)
            return
        B, n = len(plants), self.nv
        cur, nxt = (np.empty((B, n)), np.empty((B, n))), (np.empty((B, n)), np.empty((B, n)))
        tau = np.empty((B, n))
        for b, p in enumerate(plants):
            cur[0][b], cur[1][b], tau[b] = p.q, p.dq, p.held
        qs, vs, qacc, aacc = (np.empty((B, n)) for _ in range(4))
        aba = self._pooled(tau)
        stage = compiled()["visadapt.sim.integrators"].rk4_stage_rows
        for _ in range(n_steps):
            (q, v), (q_new, v_new) = cur, nxt
            stage(1, h, q, v, aba(q, v), qs, vs, qacc, aacc, q_new, v_new)
            stage(2, h, q, v, aba(qs, vs), qs, vs, qacc, aacc, q_new, v_new)
            stage(3, h, q, v, aba(qs, vs), qs, vs, qacc, aacc, q_new, v_new)
            stage(4, h, q, v, aba(qs, vs), qs, vs, qacc, aacc, q_new, v_new)
            cur, nxt = nxt, cur
        for b, p in enumerate(plants):
            p.q, p.dq = cur[0][b].copy(), cur[1][b].copy()

    def _pooled(self, tau: np.ndarray):
        """``aba(q, v) -> (B, nv)`` accelerations [rad/s^2] of the rows of ``q`` (B, nv) [rad]
        and ``v`` [rad/s] under the rows of ``tau`` [N m], by ``abaInParallel``."""
        pool, threads = self._pool, self.threads
        tau_t = np.asfortranarray(tau.T)
        a = np.empty((tau.shape[1], tau.shape[0]), order="F")

        def pooled(q, v):
            pin.abaInParallel(threads, pool, np.asfortranarray(q.T), np.asfortranarray(v.T),
                              tau_t, a)
            return np.ascontiguousarray(a.T)

        return pooled
