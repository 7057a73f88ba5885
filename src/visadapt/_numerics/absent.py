"""An optional array argument of a kernel that is not given: the one convention.

Numba types every argument of a compiled call. ``None`` in place of an array would compile
(and cache) one more specialisation of every kernel the argument passes through, and a
kernel could no longer be called with either by the same compiled code. So an optional
array a caller does not give is :func:`absent`, a zero-size array of the dimension the
kernel expects, and a kernel asks :func:`is_absent`, never the size itself. Where a flag
already says whether an array is used (an option of the law, ``with_rate``, the regressor's
coordinates), the flag decides and the absent array only fills the argument's place; the
zero-size entries of a :class:`~visadapt.laws.stage_records.StageLayout` are the same
convention for the buffers. Bookkeeping only: nothing here is a law or changes a proof.
"""

from __future__ import annotations

import numpy as np

from .jit import kernel

__all__ = ["absent", "is_absent"]


def absent(ndim: int = 1, dtype=float) -> np.ndarray:
    """A zero-size array of ``ndim`` dimensions standing for "not given" (writeable like any
    argument: a read-only array is another Numba type, so another compiled specialisation)."""
    return np.zeros((0,) * ndim, dtype=dtype)


@kernel
def is_absent(a: np.ndarray) -> bool:
    """Whether ``a`` stands for "not given" (:func:`absent`)."""
    return a.size == 0
