"""Handing memory the process freed back to the operating system.

numpy arrays and Embree BVHs of planning come and go by the hundred MB; glibc keeps
what they freed inside its heaps (one per thread that allocated: Embree builds on a
thread pool) for reuse, so a long planning loop's resident size ratchets up with
fragmentation even though nothing is alive. :func:`trim_heap` after each planned
object gives it back (measured in ``bench/bench_floor_ab.py --plan-objects``).
"""
from __future__ import annotations

import ctypes
import ctypes.util
from functools import lru_cache
from typing import Any


@lru_cache(maxsize=1)
def _malloc_trim() -> Any:
    name = ctypes.util.find_library("c")
    try:
        return ctypes.CDLL(name).malloc_trim if name else None
    except (OSError, AttributeError):  # no such C library or no malloc_trim (macOS, musl)
        return None


def trim_heap() -> bool:
    """``malloc_trim(0)``: return the free memory of every glibc heap to the system (a
    few ms). Returns whether some was returned; ``False`` (a no-op) where the C library
    has no ``malloc_trim``."""
    fn = _malloc_trim()
    return bool(fn(0)) if fn is not None else False
