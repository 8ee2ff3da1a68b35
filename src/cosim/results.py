"""Results as CSV: '# key: value' lines with the run's settings, then a header and rows.

Every result file is written atomically (`atomic_path`, `write_atomic`: the project's one
writer): into a temporary file beside it, mode 0644 and fsynced, then renamed over the
target, and the folder fsynced. An interruption while writing leaves the old file or none, never a
truncated one; the reader also refuses a file whose rows do not match its header.
"""

from __future__ import annotations

import contextlib
import csv
import errno
import json
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np

FILE_MODE = 0o644  # every file the project writes: the owner writes, anyone reads


@contextlib.contextmanager
def atomic_path(path: Path) -> Iterator[Path]:
    """A temporary path beside `path` to write to; when the block ends without an
    exception it is made mode 0644, fsynced, renamed to `path`, and the folder fsynced (the
    rename survives a power cut); removed otherwise.

    The temporary name is random and created with O_EXCL (mkstemp), so a symlink planted
    beside `path` is never followed. This is the one writer of the project's files:
    results, plots, the study store and `cosim pack` all write through it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.",
                                         suffix=".part")
    os.fchmod(handle, FILE_MODE)
    os.close(handle)
    try:
        yield Path(temporary)
        _fsync(temporary, os.O_RDONLY)
        os.replace(temporary, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(temporary)
        raise
    _fsync(path.parent, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))


def _fsync(path, flags: int) -> None:
    fd = os.open(path, flags)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write_atomic(path: Path, data: str | bytes) -> Path:
    """Write `data` (text as UTF-8) to `path` atomically, through atomic_path."""
    path = Path(path)
    with atomic_path(path) as temporary:
        temporary.write_bytes(data.encode() if isinstance(data, str) else data)
    return path


def os_problem(error: OSError) -> str:
    """An OSError in one line: the file and what is wrong with it."""
    if error.filename is None:
        return str(error)
    if error.errno == errno.ENAMETOOLONG:
        return name_too_long(error.filename)
    return f"{error.filename}: {error.strerror or error}"


def name_too_long(path) -> str:
    """ENAMETOOLONG said plainly: which name, how long, the limit."""
    parts = Path(os.fsdecode(path)).parts
    longest = max(parts, key=lambda part: len(os.fsencode(part)), default="")
    size = len(os.fsencode(longest))
    if size > 255:
        made = " (the temporary name a file is written under, from the name given)" \
            if longest.startswith(".") and longest.endswith(".part") else ""
        return (f"name too long for the file system: {longest[:40]}... is {size} bytes"
                f"{made}, at most 255 per file or folder name")
    return f"path too long for the file system: {os.fsdecode(path)[:80]}..."


def output_problems(folder: Path, file_names: list[str]) -> list[str]:
    """Why results could not be written into `folder` as `file_names` (empty if they
    can): checked before a run, not after it. Creates the folder."""
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        return [f"--output {folder}: not a folder"]
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        return [f"--output {folder}: cannot create the folder ({error.strerror})"]
    if not folder.is_dir():
        return [f"--output {folder}: not a folder"]
    if not os.access(folder, os.W_OK | os.X_OK):
        return [f"--output {folder}: not writable (no permission to create files there)"]
    try:
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as error:
        return [f"--output {folder}: not writable ({error.strerror})"]
    return [f"--output {folder}: {name} exists and is not a file" for name in file_names
            if (folder / name).exists() and not (folder / name).is_file()]


def write_csv(path: Path, columns: dict[str, np.ndarray], metadata: dict) -> Path:
    path = Path(path)
    names = list(columns)
    with atomic_path(path) as temporary, temporary.open("w", newline="") as f:
        for key, value in metadata.items():
            f.write(f"# {key}: {json.dumps(value)}\n")
        writer = csv.writer(f)
        writer.writerow(names)
        writer.writerows(zip(*(np.asarray(columns[n]).tolist() for n in names), strict=True))
    return path


def read_csv(path: Path) -> tuple[dict[str, np.ndarray], dict]:
    """Columns by name, and the metadata. ValueError for a file that is not a whole
    result (no header, a row of the wrong length, a value that is not a number)."""
    metadata, header, rows = {}, None, []
    with Path(path).open() as f:
        for number, line in enumerate(f, 1):
            if line.startswith("#"):
                key, _, value = line[1:].partition(":")
                try:
                    metadata[key.strip()] = json.loads(value)
                except json.JSONDecodeError:
                    raise ValueError(f"line {number}: metadata '{key.strip()}' is not "
                                     "JSON") from None
            elif header is None:
                header = next(csv.reader([line]))
            elif not line.endswith("\n"):  # every row the writer writes ends one
                raise ValueError(f"line {number} is incomplete (a truncated file)")
            elif line.strip():
                row = line.split(",")
                if len(row) != len(header):
                    raise ValueError(f"line {number} has {len(row)} values, the header "
                                     f"{len(header)}")
                try:
                    rows.append([float(x) for x in row])
                except ValueError:
                    raise ValueError(f"line {number}: not a number") from None
    if header is None:
        raise ValueError("no header row")
    data = np.array(rows, float).reshape(-1, len(header))
    return {name: data[:, i] for i, name in enumerate(header)}, metadata
