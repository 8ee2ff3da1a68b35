"""Loads the compiled equations (kernel.c) through ctypes, building them if needed.

The shared library sits beside kernel.c as `_kernel.so`. `make` builds it; if it is missing
or older than the source, the first load builds it with the C compiler (cc). Without a
compiler the model falls back to the numpy reference (correct, about 100x slower), and
says so once.
"""

from __future__ import annotations

import ctypes
import os
import shutil
import subprocess
import warnings
from pathlib import Path

SOURCE = Path(__file__).with_name("kernel.c")
LIBRARY = Path(__file__).with_name("_kernel.so")
CFLAGS = ["-O2", "-std=c99", "-fPIC", "-shared"]

_double_p = ctypes.POINTER(ctypes.c_double)
_cached: ctypes.CDLL | None = None
_tried = False


def build(output: Path = LIBRARY) -> Path:
    """Compile kernel.c into `output` (atomically: a half-written library is never loaded)."""
    compiler = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if compiler is None:
        raise RuntimeError("no C compiler (cc) found to build the tether kernel")
    temporary = output.with_name(f".{output.name}.{os.getpid()}.tmp")
    subprocess.run([compiler, *CFLAGS, str(SOURCE), "-o", str(temporary), "-lm"], check=True,
                   capture_output=True, text=True)
    os.replace(temporary, output)
    return output


def _stale() -> bool:
    if not LIBRARY.exists():
        return True
    # In an FMU the source and library are unpacked together; only rebuild if writable.
    return (SOURCE.exists() and SOURCE.stat().st_mtime > LIBRARY.stat().st_mtime
            and os.access(LIBRARY.parent, os.W_OK))


def load() -> ctypes.CDLL | None:
    """The kernel library, or None when it cannot be had (then use the numpy reference)."""
    global _cached, _tried
    if _tried:
        return _cached
    _tried = True
    try:
        if _stale():
            build()
        lib = ctypes.CDLL(str(LIBRARY))
    except (OSError, RuntimeError, subprocess.CalledProcessError) as error:
        warnings.warn(f"tether kernel unavailable ({error}); using the numpy reference",
                      RuntimeWarning, stacklevel=2)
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
