"""FMU archives at the front door: what makes a file given as an FMU unusable, found from
the archive's directory before anything is extracted (`cosim run`, `validate`, `info`,
`pack` and the studies' preflight call it). An extracted copy that fails to load was left
in the temp folder (1.1 MB each time); a refusal here extracts nothing.

Refused, each with one line saying why: an empty file, a file that is not a zip archive
(a text file named .fmu), a member whose name is absolute, has a backslash or a drive
letter, or climbs out with `..` (FMI 2.0 names members with forward slashes, relative to
the archive's root), a symlink member, no modelDescription.xml, a model description that
is not an FMI 2.0 or 3.0 co-simulation one (a Model-Exchange-only FMU: this master
runs co-simulation), no `binaries/` folder, and (where the FMU is to be run here) no binary of
its model identifier for this platform.
"""

from __future__ import annotations

import stat
import zipfile
from pathlib import Path, PurePosixPath

MODEL_DESCRIPTION = "modelDescription.xml"


class ArchiveError(ValueError):
    """The file cannot be used as an FMU: says why, in one line."""


def member_problem(name: str) -> str | None:
    if "\\" in name:
        return f"member name '{name}' has a backslash (FMI names members with '/')"
    if name.startswith("/") or (len(name) > 1 and name[1] == ":"):
        return f"member name '{name}' is absolute"
    if ".." in PurePosixPath(name).parts:
        return f"member name '{name}' leaves the archive ('..')"
    return None


def one_line(error: BaseException) -> str:
    """An error's message on one line: its first line, and how many more it had (FMPy's
    schema validation lists every problem, one per line)."""
    lines = [line.strip() for line in str(error).splitlines() if line.strip()]
    if not lines:
        return type(error).__name__
    more = len(lines) - 1
    return lines[0].rstrip(":") + (f" (and {more} more line{'s' * (more > 1)})" if more else "")


def check_fmu(path: str | Path, *, here: bool = True,
              versions: tuple[str, ...] = ("2.0", "3.0")):
    """The FMU's model description if `path` is a usable co-simulation archive of one of
    the FMI `versions` (the master hosts 2.0 and 3.0), else ArchiveError. `here`: it
    must have a binary for this platform (to be run or validated here; `cosim pack`
    packs for other tools and asks only for binaries/)."""
    path = Path(path)
    if not path.is_file():
        raise ArchiveError(f"FMU not found: {path}")
    if path.stat().st_size == 0:
        raise ArchiveError(f"{path}: not an FMU (an empty file)")
    try:
        archive = zipfile.ZipFile(path)
    except (zipfile.BadZipFile, OSError, ValueError) as error:
        raise ArchiveError(f"{path}: not an FMU (not a zip archive: {one_line(error)})") from None
    with archive:
        infos = archive.infolist()
        for info in infos:
            if problem := member_problem(info.filename):
                raise ArchiveError(f"{path}: not a safe FMU archive: {problem}")
            if stat.S_ISLNK(info.external_attr >> 16):
                raise ArchiveError(f"{path}: not a safe FMU archive: member '{info.filename}' "
                                   "is a symlink")
        names = {info.filename for info in infos}
    if MODEL_DESCRIPTION not in names:
        raise ArchiveError(f"{path}: not an FMU (no {MODEL_DESCRIPTION})")
    from fmpy import platform, platform_tuple, read_model_description, sharedLibraryExtension

    try:
        description = read_model_description(str(path))
    except Exception as error:  # broken XML, not FMI 2.0's schema, ...
        raise ArchiveError(f"{path}: not an FMU ({one_line(error)})") from None
    if description.fmiVersion not in versions:
        raise ArchiveError(f"{path}: FMI {description.fmiVersion}, not "
                           f"{' or '.join(versions)} (this master hosts FMI 2.0 and 3.0 "
                           "co-simulation FMUs)")
    if description.coSimulation is None:
        raise ArchiveError(f"{path}: a Model Exchange FMU without Co-Simulation (this master "
                           "hosts co-simulation FMUs)")
    if not any(name.startswith("binaries/") for name in names):
        raise ArchiveError(f"{path}: no binaries/ folder (an FMU without its compiled "
                           "model cannot run)")
    folder = platform_tuple if description.fmiVersion.startswith("3") else platform
    binary = (f"binaries/{folder}/{description.coSimulation.modelIdentifier}"
              f"{sharedLibraryExtension}")
    if here and binary not in names:
        raise ArchiveError(f"{path}: no {binary} (no binary for this platform)")
    return description
