"""C parts of the project (the tether kernel, the master's executor, the FMU status shim):
compiled with the machine's C compiler, beside their source, on first use.

A library is rebuilt when it is missing or older than its source (and its folder is
writable: inside an unpacked FMU it is prebuilt). It is written atomically, so a
half-written library is never loaded by a process racing this one.
"""

from __future__ import annotations

import ctypes
import os
import shutil
import subprocess
import warnings
from pathlib import Path

CFLAGS = ["-O2", "-std=c99", "-fPIC", "-shared"]


def compiler() -> str:
    found = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if found is None:
        raise RuntimeError("no C compiler (cc) found")
    return found


def compile_library(source: Path, output: Path, flags: tuple[str, ...] = (),
                    libraries: tuple[str, ...] = ("-lm",)) -> Path:
    temporary = output.with_name(f".{output.name}.{os.getpid()}.tmp")
    subprocess.run([compiler(), *CFLAGS, *flags, str(source), "-o", str(temporary),
                    *libraries], check=True, capture_output=True, text=True)
    os.replace(temporary, output)
    return output


def stale(source: Path, library: Path) -> bool:
    if not library.exists():
        return True
    return (source.exists() and source.stat().st_mtime > library.stat().st_mtime
            and os.access(library.parent, os.W_OK))


def load(source: Path, library: Path, what: str) -> ctypes.CDLL | None:
    """The library, built if needed; None (with one warning naming `what`) if it cannot be
    had: the caller then falls back to its Python version."""
    try:
        if stale(source, library):
            compile_library(source, library)
        return ctypes.CDLL(str(library))
    except (OSError, RuntimeError, subprocess.CalledProcessError) as error:
        detail = getattr(error, "stderr", None) or error
        warnings.warn(f"{what} unavailable ({detail}); using the Python version",
                      RuntimeWarning, stacklevel=3)
        return None
