"""Tests of the quick load of cached kernels: same results, numba's registries left unloaded."""

from __future__ import annotations

from pathlib import Path

from conftest import fresh_python

KERNEL = """
import numpy as np
from numba import njit


@njit(cache=True)
def weighted(x, w):
    out = np.empty_like(x)
    total = 0.0
    for i in range(len(x)):
        out[i] = x[i] * w
        total += out[i]
    return out, total
"""

PROBE = """
import sys
sys.path.insert(0, {folder!r})
from cfest.kernel_cache import fast_kernel_loads
with fast_kernel_loads():
    import numpy as np
    import kern
    out, total = kern.weighted(np.arange(5.0), 1.5)
    hits = sum(kern.weighted.stats.cache_hits.values())
    from numba.core.caching import Cache
    swapped = Cache.load_overload.__name__
print(out.tolist(), total, hits, 'numba.np.npyimpl' in sys.modules, swapped,
      Cache.load_overload.__name__)
"""


def test_cached_kernel_loads_without_numbas_registries(tmp_path: Path) -> None:
    """A kernel compiled under the swap (a cache miss) and then loaded from the cache gives
    the same results; the load leaves numba's NumPy registry unloaded, which numba's own
    load (CFEST_FULL_KERNEL_LOADS=1) imports; the swap is undone after the block."""
    (tmp_path / "kern.py").write_text(KERNEL)
    probe = PROBE.format(folder=str(tmp_path))
    result = "[0.0, 1.5, 3.0, 4.5, 6.0] 15.0"
    here = {"NUMBA_CACHE_DIR": None}  # the cache beside kern.py, in its __pycache__
    compiled = fresh_python(probe, **here)
    assert compiled == f"{result} 0 True _load_without_refresh load_overload"
    assert list((tmp_path / "__pycache__").glob("kern.weighted-*.nbi"))
    quick = fresh_python(probe, **here)
    assert quick == f"{result} 1 False _load_without_refresh load_overload"
    full = fresh_python(probe, CFEST_FULL_KERNEL_LOADS="1", **here)
    assert full == f"{result} 1 True load_overload load_overload"


def test_commands_without_kernels_leave_numba_unloaded() -> None:
    """`cfest --version` under `main` (which makes the swap on numba's import) does not
    import numba."""
    probe = (
        "import sys\nfrom cfest.cli import main\n"
        "try:\n    main(['--version'])\nexcept SystemExit:\n    pass\n"
        "print('numba' in sys.modules)"
    )
    assert fresh_python(probe).splitlines()[-1] == "False"
