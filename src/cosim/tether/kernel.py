"""Loads the compiled equations (kernel.c) through ctypes, building them if needed.

The shared library sits beside kernel.c as `_kernel.so` (built by cosim.native on first
use, or by `make`). Without a compiler the model falls back to the numpy reference
(correct, about 100x slower), and says so once.
"""

from __future__ import annotations

import ctypes
from pathlib import Path

from cosim import native

SOURCE = Path(__file__).with_name("kernel.c")
LIBRARY = Path(__file__).with_name("_kernel.so")

_double_p = ctypes.POINTER(ctypes.c_double)
_cached: ctypes.CDLL | None = None
_tried = False


def build(output: Path = LIBRARY) -> Path:
    """Compile kernel.c into `output`."""
    return native.compile_library(SOURCE, output)


def load() -> ctypes.CDLL | None:
    """The kernel library, or None when it cannot be had (then use the numpy reference)."""
    global _cached, _tried
    if _tried:
        return _cached
    _tried = True
    lib = native.load(SOURCE, LIBRARY, "tether kernel")
    if lib is None:
        return None
    lib.tether_derivatives.restype = ctypes.c_double
    lib.tether_derivatives.argtypes = [ctypes.c_double, _double_p, ctypes.c_int, _double_p,
                                       _double_p, _double_p, _double_p]
    lib.tether_derivatives_dense.restype = ctypes.c_double
    lib.tether_derivatives_dense.argtypes = [*lib.tether_derivatives.argtypes, _double_p]
    lib.tether_rk4.restype = ctypes.c_int
    lib.tether_rk4.argtypes = [ctypes.c_double, ctypes.c_double, ctypes.c_int, _double_p,
                               ctypes.c_int, _double_p, _double_p, _double_p, ctypes.c_int,
                               _double_p]
    lib.tether_observe.restype = None
    lib.tether_observe.argtypes = [ctypes.c_double, _double_p, ctypes.c_int, _double_p,
                                   _double_p, _double_p, _double_p, _double_p]
    _cached = lib
    return lib


def pointer(array) -> ctypes._Pointer:
    """A C pointer into a contiguous float64 numpy array (which must outlive it)."""
    return array.ctypes.data_as(_double_p)
