"""The servo log's compiled row copy writes what numpy's concatenate writes.

:func:`~visadapt.servo.log_row.write_row` replaces the log's ``np.concatenate`` and element
stores by one compiled call: on seeded rows (the loop's sizes, read-only estimates, both
damping flags) the two tables are equal bit for bit; sizes that do not fill the row write
nothing; values of types it was not compiled for fall back to numpy with the same rows.
"""

from __future__ import annotations

import numpy as np
import pytest

from visadapt._numerics.jit import compiled, numba_available
from visadapt.laws.step_result import StepResult
from visadapt.servo.log import ServoLog
from visadapt.servo.log_row import write_row
from visadapt.servo.tick_limits import warm_tick

NQ, NV, NPTS, NEST = 7, 7, 2, 12


def _rows(rng, n):
    for k in range(n):
        est = rng.normal(size=NEST)
        est.flags.writeable = False  # (the law's estimates are read-only)
        res = StepResult(rng.normal(size=NV), rng.normal(size=NEST), rng.normal(size=2 * NPTS),
                         rng.uniform(0.2, 2.0, NPTS), float(rng.uniform(1, 50)),
                         rng.normal(size=NV), rng.normal(size=NV), damped=bool(k % 3 == 0))
        yield (1e-3 * k, rng.normal(size=NQ), rng.normal(size=NV), est,
               *(rng.normal(size=2 * NPTS) * 100 for _ in range(4)), res.command, res,
               np.clip(res.command, -0.5, 0.5))


def _table(compiled_row: bool, rows) -> np.ndarray:
    log = ServoLog(NQ, NV, NPTS, NEST, True, capacity=8, compiled=compiled_row)
    for t, q, dq, est, x, dx, xd, dxd, cmd, res, sent in rows:
        log.row(t, q, dq, est, x, dx, xd, dxd, cmd, res, sent)
    return log.table


@pytest.mark.skipif(not numba_available(), reason="the compiled row copy")
def test_the_compiled_row_is_numpys_row():
    warm_tick()  # (loads the kernel as the loop's construction does)
    rows = list(_rows(np.random.default_rng(3), 40))  # (40 rows: the log's blocks grow)
    a, b = _table(True, rows), _table(False, rows)
    assert a.shape == (40, 1 + 2 * NQ + NEST + 8 * NPTS + 3 * NV + NPTS + 2)
    assert np.array_equal(a, b)
    assert set(a[:, -1]) == {0.0, 1.0}


@pytest.mark.skipif(not numba_available(), reason="the compiled row copy")
def test_other_types_fall_back_to_numpy_with_the_same_rows():
    warm_tick()
    rows = list(_rows(np.random.default_rng(4), 6))
    strided = [(t, np.repeat(q, 2)[::2], *rest) for t, q, *rest in rows]  # (not contiguous)
    log = ServoLog(NQ, NV, NPTS, NEST, True, compiled=True)
    for t, q, dq, est, x, dx, xd, dxd, cmd, res, sent in strided:
        log.row(t, q, dq, est, x, dx, xd, dxd, cmd, res, sent)
    assert log._write is None  # (switched to numpy once)
    assert np.array_equal(log.table, _table(False, rows))


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_sizes_that_do_not_fill_the_row_write_nothing(backend):
    if backend == "numba" and not numba_available():
        pytest.skip("the compiled row copy")
    fn = compiled()["visadapt.servo.log_row"].write_row if backend == "numba" else write_row
    if backend == "numba":
        warm_tick()
    z, est = np.zeros(3), np.zeros(3)
    est.flags.writeable = False  # (the compiled signature's read-only estimates)
    row = np.full(3 * 11 + 3, 7.0)
    assert fn(row, 0.5, z, z, est, *(z,) * 8, 2.0, True) == row.size
    assert row[0] == 0.5 and row[-2] == 2.0 and row[-1] == 1.0 and not row[1:-2].any()
    row[:] = 7.0
    assert fn(row, 0.5, z, z, est, *(z,) * 7, np.zeros(4), 2.0, False) == -1
    assert (row == 7.0).all()
