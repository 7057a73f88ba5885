"""The compiled backend's cache loads (visadapt._numerics.jit): a kernel found in Numba's
cache loads without Numba's lowering registries, and one that is not there still compiles."""

from __future__ import annotations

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
    d = numba.njit(cache=True)(kern.twice)
    d = _lean_cache_loads(d) if sys.argv[2] == "lean" else d
    r = d(np.arange(3.0))
    print(r.tolist(), "numba.np.arraymath" in sys.modules, sum(d.stats.cache_hits.values()))
""")


def _call(tmp_path, loader: str) -> str:
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    out = subprocess.run([sys.executable, "-c", _CALL, str(tmp_path), loader], env=env,
                         capture_output=True, text=True, timeout=300, check=True)
    return out.stdout.strip()


@pytest.mark.slow
def test_a_cached_kernel_loads_without_the_lowering_registries(tmp_path):
    (tmp_path / "kern.py").write_text(_KERNEL)
    # a cold cache: the lean loader finds nothing, Numba compiles (its array lowering
    # imported, as for any compile) and caches
    assert _call(tmp_path, "lean") == "[0.0, 2.0, 4.0] True 0"
    # warm: loaded from the cache, the same result, Numba's array lowering never imported
    # (Numba's own loader imports every lowering registry before loading)
    assert _call(tmp_path, "lean") == "[0.0, 2.0, 4.0] False 1"
