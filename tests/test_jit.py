"""The compiled backend's cache loads (visadapt._numerics.jit): a kernel found in Numba's
cache loads without refreshing Numba's target context (importing and installing every
lowering registry), with the same result; Numba's own loader refreshes it."""

from __future__ import annotations

import importlib.util
import sys

import numpy as np
import pytest

numba = pytest.importorskip("numba")

from numba.core.registry import cpu_target  # noqa: E402

from visadapt._numerics.jit import _lean_cache_loads  # noqa: E402

_KERNEL = "def twice(a):\n    return a * 2.0\n"  # allocates: the loaded code needs Numba's runtime


@pytest.mark.slow  # (the compile refreshes the context: about a second the first time)
def test_a_cached_kernel_loads_without_refreshing_the_target_context(tmp_path, monkeypatch):
    (tmp_path / "kern.py").write_text(_KERNEL)
    spec = importlib.util.spec_from_file_location("kern", tmp_path / "kern.py")
    kern = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, "kern", kern)  # (Numba's cache names the module; removed after)
    spec.loader.exec_module(kern)
    # the cache folder is read when a dispatcher is made: tmp_path's, for this test only
    monkeypatch.setattr(numba.config, "CACHE_DIR", str(tmp_path / "cache"))
    a = np.arange(3.0)
    first = numba.njit(cache=True)(kern.twice)
    assert first(a).tolist() == [0.0, 2.0, 4.0]
    assert sum(first.stats.cache_misses.values()) == 1  # compiled and saved

    ctx = cpu_target.target_context
    plain_refresh, refreshes = ctx.refresh, []
    monkeypatch.setattr(ctx, "refresh", lambda: (refreshes.append(1), plain_refresh())[1])
    lean = _lean_cache_loads(numba.njit(cache=True)(kern.twice))
    assert lean(a).tolist() == [0.0, 2.0, 4.0]
    assert sum(lean.stats.cache_hits.values()) == 1 and refreshes == []  # loaded, no refresh
    plain = numba.njit(cache=True)(kern.twice)
    assert plain(a).tolist() == [0.0, 2.0, 4.0]
    assert sum(plain.stats.cache_hits.values()) == 1 and refreshes == [1]  # Numba's loader
