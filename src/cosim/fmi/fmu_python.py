"""The Python side of an FMU's start in any host: shipped in each FMU's resources and used
by its status shim (status_shim.c), never imported as part of `cosim`.

Two uses, one file, so the build and the shim agree on what an interpreter is:

1. Run as a script by some python (`python -I fmu_python.py`): prints the *record* of
   that interpreter, one `key=value` per line:
   `version` (major.minor), `executable`, `home` (sys.base_prefix, where the standard
   library is), `libpython` (the shared library to load; empty if there is none) and one
   `site=` line per site-packages folder (a venv's own, not its base's). The build writes
   the build interpreter's record into the FMU (resources/cosim_python.txt); the shim
   runs it with the python named by COSIM_FMU_PYTHON.
2. Executed by the shim inside the interpreter, before pythonfmu creates the slave:
   `prepare(resources, record)` adds the record's site folders (only when the shim has
   just started the interpreter; `record` is empty when the host runs Python already),
   checks the FMU's requirements import, and forgets the FMU's bundled modules when they
   were imported from another folder (another extraction of this FMU, maybe deleted).
   It returns "" or one sentence saying what is missing; it never raises.
"""

from __future__ import annotations

import os
import sys

REQUIREMENTS = "requirements.txt"
SLAVE_MODULE = "slavemodule.txt"
BUNDLE_PREFIX = "cosim_fmu_"
OVERRIDE = "COSIM_FMU_PYTHON"  # as the shim reads it


def shared_library() -> str:
    """The interpreter's libpython (the .so a non-Python host must load), or ""."""
    import sysconfig

    names = [sysconfig.get_config_var(key) or "" for key in ("INSTSONAME", "LDLIBRARY")]
    folders = [sysconfig.get_config_var("LIBDIR") or "", os.path.join(sys.base_prefix, "lib")]
    if multiarch := sysconfig.get_config_var("MULTIARCH"):
        folders.append(os.path.join(sys.base_prefix, "lib", multiarch))
    for folder in folders:
        for name in names:
            path = os.path.join(folder, name)
            if ".so" in name and os.path.isfile(path):
                return os.path.realpath(path)
    return ""


def record() -> str:
    import site

    lines = [f"version={sys.version_info[0]}.{sys.version_info[1]}",
             f"executable={sys.executable}", f"home={sys.base_prefix}",
             f"libpython={shared_library()}"]
    lines += [f"site={folder}" for folder in site.getsitepackages() if os.path.isdir(folder)]
    return "\n".join(lines) + "\n"


def requirement_names(resources: str) -> list[str]:
    """Import names of the FMU's requirements ("numpy==2.4.6" -> "numpy")."""
    try:
        with open(os.path.join(resources, REQUIREMENTS), encoding="utf-8") as file:
            lines = file.read().splitlines()
    except OSError:
        return []
    names = []
    for line in lines:
        line = line.split("#", 1)[0].strip()
        for separator in "=<>!~[; ":
            line = line.split(separator, 1)[0]
        if line:
            names.append(line.replace("-", "_").lower())
    return names


def missing_requirements(resources: str) -> list[str]:
    import importlib

    missing = []
    for name in requirement_names(resources):
        try:
            importlib.import_module(name)
        except Exception as error:  # any failure to import is "missing"
            missing.append(f"{name} ({type(error).__name__}: {error})")
    return missing


def forget_foreign_modules(resources: str) -> None:
    """Drop the FMU's bundled package and slave module from sys.modules if they were
    imported from a folder that is gone: a host that extracted this FMU before and deleted
    that copy (FMPy's simulate_fmu does) must not hand this instance stale modules.

    A copy from another extraction that still exists is kept: the digest in the bundle's
    name says its code is this one, and replacing modules that live instances use would
    leave their objects with classes no longer in sys.modules (pickling their states, for
    fmi2SerializeFMUstate, then fails)."""
    try:
        with open(os.path.join(resources, SLAVE_MODULE), encoding="utf-8") as file:
            module = file.read().strip()
        bundles = [name for name in os.listdir(resources) if name.startswith(BUNDLE_PREFIX)]
    except OSError:
        return
    # a snapshot: another thread (a Dask worker's) may import meanwhile
    loaded = dict(sys.modules)
    owned = [name for name in loaded
             if name == module or any(name == b or name.startswith(b + ".") for b in bundles)]
    files = [getattr(loaded[name], "__file__", None) or "" for name in owned]
    if all(os.path.exists(file) for file in files):
        return
    for name in owned:  # one copy is gone: forget them all, or the two would mix
        sys.modules.pop(name, None)


def add_sites(text: str) -> None:
    import site

    for line in text.splitlines():
        key, _, value = line.partition("=")
        if key == "site" and value and value not in sys.path:
            site.addsitedir(value)


def prepare(resources: str, text: str) -> str:
    try:
        if text:
            add_sites(text)
        forget_foreign_modules(resources)
        missing = missing_requirements(resources)
    except Exception as error:  # the shim turns this into a refusal
        return f"the FMU's start-up failed ({type(error).__name__}: {error})"
    if missing:
        # OVERRIDE is read only where the shim starts Python: in a Python host (no record
        # text) the host's own interpreter is the one to fix
        remedy = (f"install the FMU's {REQUIREMENTS} into that Python, or set {OVERRIDE} to "
                  "a python executable or venv that has them" if text else
                  f"this is the host's own Python: install the FMU's {REQUIREMENTS} into it "
                  f"({OVERRIDE} applies only to hosts that do not run Python)")
        return (f"Python {sys.version.split()[0]} ({sys.executable or sys.base_prefix}) "
                f"cannot import {', '.join(missing)} (searched {os.pathsep.join(sys.path)}); "
                + remedy)
    return ""


if __name__ == "__main__":
    sys.stdout.write(record())
