"""The compiled backend's cache loads (visadapt._numerics.jit): a kernel found in Numba's
cache loads without Numba's lowering registries."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
import textwrap

import pytest

pytest.importorskip("numba")

_KERNEL = "def twice(a):\n    return a * 2.0\n"  # allocates: the loaded code needs Numba's runtime

_CALL = textwrap.dedent("""
    import sys
    import numba
    import numpy as np
    sys.path.insert(0, sys.argv[1])
    import kern
    from visadapt._numerics.jit import _lean_cache_loads
    d = _lean_cache_loads(numba.njit(cache=True)(kern.twice))
    r = d(np.arange(3.0))
    print(r.tolist(), "numba.np.arraymath" in sys.modules, sum(d.stats.cache_hits.values()))
""")


def _lean_call(tmp_path) -> str:
    """``twice`` run by a fresh process through :func:`_lean_cache_loads` on ``tmp_path``'s cache."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    out = subprocess.run([sys.executable, "-c", _CALL, str(tmp_path)], env=env,
                         capture_output=True, text=True, timeout=300, check=True)
    return out.stdout.strip()


@pytest.mark.slow
def test_a_cached_kernel_loads_without_the_lowering_registries(tmp_path, monkeypatch):
    import numba
    import numpy as np

    (tmp_path / "kern.py").write_text(_KERNEL)
    spec = importlib.util.spec_from_file_location("kern", tmp_path / "kern.py")
    kern = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, "kern", kern)  # (Numba's cache names the module; removed after)
    spec.loader.exec_module(kern)

    # compiled here into tmp_path's cache (the folder is read when a dispatcher is made)
    monkeypatch.setattr(numba.config, "CACHE_DIR", str(tmp_path / "cache"))
    d = numba.njit(cache=True)(kern.twice)
    assert d(np.arange(3.0)).tolist() == [0.0, 2.0, 4.0]
    assert sum(d.stats.cache_misses.values()) == 1
    # a fresh process loads it from the cache: the same result, Numba's array lowering never
    # imported (Numba's own loader imports every lowering registry before loading)
    assert _lean_call(tmp_path) == "[0.0, 2.0, 4.0] False 1"
