"""Loading cfest's compiled kernels from numba's on-disk cache without the full set-up.

cfest's kernels are compiled once (`cache=True`) and loaded from the cache on every
later command. numba's loader first refreshes its target context: it imports and
registers every implementation numba has (the CPython and NumPy libraries, with
scipy for the BLAS check), as a compile would need. A cached kernel needs none of
that: its machine code is linked and only its runtime (NRT) must be up. The refresh
is 0.3-0.9 s of a command on this project's machine, half its start-up.

`fast_kernel_loads` swaps numba's `Cache.load_overload` for one that starts the
runtime and loads, skipping the refresh. A cache miss is unchanged: numba's compiler
refreshes the contexts itself before it compiles. The swap is made only where numba's
cache class has the expected shape, is undone on exit, and is off with
`CFEST_FULL_KERNEL_LOADS=1`.
"""

from __future__ import annotations

import contextlib
import importlib.abc
import importlib.machinery
import os
import sys
from collections.abc import Callable, Iterator
from typing import Any

DISABLE_VARIABLE = "CFEST_FULL_KERNEL_LOADS"
CACHE_MODULE = "numba.core.caching"


def _load_without_refresh(self: Any, sig: Any, target_context: Any) -> Any:
    """numba's `Cache.load_overload` less its `target_context.refresh()`."""
    from numba.core.runtime import nrt

    nrt.rtsys.initialize(target_context)  # what the refresh did that a load needs
    with self._guard_against_spurious_io_errors():
        return self._load_overload(sig, target_context)
    return None  # the guard swallowed an I/O error (Windows): compile instead


def _cache_class() -> Any:
    """numba's file cache class, or None where it lacks what the swap relies on.

    Called as numba's cache module finishes loading, inside numba's own import: it
    looks the module up rather than importing anything of numba.
    """
    cache = getattr(sys.modules.get(CACHE_MODULE), "Cache", None)
    needed = ("load_overload", "_load_overload", "_guard_against_spurious_io_errors")
    if cache is None or not all(hasattr(cache, name) for name in needed):
        return None
    return cache


class _SwapOnImport(importlib.abc.MetaPathFinder):
    """Makes the swap when numba's cache module is first imported, not before.

    Commands that run no kernel (`--help`, `--version`) then never import numba.
    """

    def __init__(self, swap: Callable[[], None]) -> None:
        self.swap = swap

    def find_spec(self, name: str, path: Any, target: Any = None) -> Any:
        if name != CACHE_MODULE:
            return None
        spec = importlib.machinery.PathFinder.find_spec(name, path)
        if spec is None or not hasattr(spec.loader, "exec_module"):
            return None
        run = spec.loader.exec_module

        def exec_module(module: Any) -> None:
            run(module)
            self.swap()

        spec.loader.exec_module = exec_module  # type: ignore[method-assign]
        return spec


@contextlib.contextmanager
def fast_kernel_loads() -> Iterator[None]:
    """Within the block, cached kernels load without refreshing numba's contexts.

    The swap is made when numba is imported (at once if it already is), only where
    numba's cache class has the expected shape, and not with CFEST_FULL_KERNEL_LOADS=1.
    """
    if os.environ.get(DISABLE_VARIABLE) == "1":
        yield
        return
    swapped: list[tuple[Any, Any]] = []

    def swap() -> None:
        cache = _cache_class()
        if cache is not None and not swapped:
            swapped.append((cache, cache.load_overload))
            cache.load_overload = _load_without_refresh

    finder = None
    if CACHE_MODULE in sys.modules:
        swap()
    else:
        finder = _SwapOnImport(swap)
        sys.meta_path.insert(0, finder)
    try:
        yield
    finally:
        if finder is not None:
            sys.meta_path.remove(finder)
        for cache, original in swapped:
            cache.load_overload = original
