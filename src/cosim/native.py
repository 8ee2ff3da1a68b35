"""C parts of the project (the tether kernel, the master's executor, the FMU status shim):
compiled with the machine's C compiler.

Libraries are written atomically, so a half-written library is never loaded by a process
racing this one.

- The tether kernel, which FMUs ship, is named by `content_hash` (its source's bytes and
  the compile flags) and never rebuilt inside an FMU (cosim.tether.kernel). Each content is
  loaded once per process, whichever copy of cosim asks (`load_once`): a host that extracts
  one FMU many times maps one library.
- `load` (the master's executor, only in the source tree) builds a library beside its
  source when it is missing or older than the source.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import sys
import threading
import types
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path

CFLAGS = ["-O2", "-std=c99", "-fPIC", "-shared"]
# A module no copy of cosim renames, so every copy in a process (the source tree's, each
# FMU's cosim_fmu_<digest>) finds the same libraries in it
REGISTRY = "cosim_native_libraries"


def compiler() -> str:
    found = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if found is None:
        raise RuntimeError("no C compiler (cc) found")
    return found


def compile_library(source: Path | Sequence[Path], output: Path, flags: tuple[str, ...] = (),
                    libraries: tuple[str, ...] = ("-lm",)) -> Path:
    """One shared library from one source file or several."""
    sources = [str(source)] if isinstance(source, Path) else [str(s) for s in source]
    temporary = output.with_name(f".{output.name}.{os.getpid()}.tmp")
    subprocess.run([compiler(), *CFLAGS, *flags, *sources, "-o", str(temporary),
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


def content_hash(source: Path, flags: tuple[str, ...] = (),
                 libraries: tuple[str, ...] = ("-lm",)) -> str:
    """SHA-256 (hex) of what `compile_library(source, ..., flags, libraries)` builds from:
    the compile flags and the source's bytes. File times play no part."""
    hashed = hashlib.sha256()
    hashed.update("\0".join(["flags", *CFLAGS, *flags, "libraries", *libraries]).encode())
    hashed.update(b"\0source\0" + source.read_bytes())
    return hashed.hexdigest()


def _registry() -> types.ModuleType:
    registry = sys.modules.get(REGISTRY)
    if registry is None:
        fresh = types.ModuleType(REGISTRY, "Compiled libraries loaded in this process, by "
                                           "content hash (cosim.native.load_once)")
        fresh.libraries = {}  # type: ignore[attr-defined]
        fresh.lock = threading.Lock()  # type: ignore[attr-defined]
        registry = sys.modules.setdefault(REGISTRY, fresh)
    return registry


def load_once(key: str, open_library: Callable[[], ctypes.CDLL]) -> ctypes.CDLL:
    """The library loaded in this process under `key` (a content hash), by any copy of
    cosim; `open_library` is called only when there is none yet (and may raise).

    A library stays mapped until the process ends (ctypes never unloads one), so loading
    the same content again from each new extraction of an FMU would map one more copy per
    load. The first copy stays usable when its file is deleted."""
    registry = _registry()
    with registry.lock:
        library = registry.libraries.get(key)
        if library is None:
            library = registry.libraries[key] = open_library()
        return library
