"""The files a study's runs need, as bytes: the scenarios (.ssd), their parameter sets
(.ssv) and the FMUs they name, with their relative layout kept (an .ssd names its FMU as
`../build/fmus/X.fmu`). The client reads them once; each worker writes them once into its
own local directory and runs from there, so workers need neither the build folder nor a
shared filesystem.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

from cosim.ssp import NS, ScenarioError, read_ssd

MARKER = ".complete"


def sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


@dataclass(frozen=True)
class Bundle:
    root: Path  # the folder the relative names start from (on the client)
    files: dict[str, bytes]  # relative name -> content
    scenario_files: dict[str, list[str]]  # .ssd -> its .ssd and .ssv names
    scenario_fmus: dict[str, list[str]]  # .ssd -> its FMUs' names

    @classmethod
    def from_scenarios(cls, scenarios: list[Path]) -> Bundle:
        paths: dict[Path, tuple[list[Path], list[Path]]] = {}
        for ssd in scenarios:
            ssd = Path(ssd).resolve()
            read_ssd(ssd)  # a scenario the runs can read, or its one-line refusal
            texts = [ssd, *parameter_sets(ssd)]
            fmus = component_sources(ssd)
            for fmu in fmus:
                if not fmu.is_file():
                    raise ScenarioError(f"FMU not found: {fmu} (`make fmus` builds the "
                                        "project's FMUs)")
            paths[ssd] = (texts, fmus)
        every = [p for texts, fmus in paths.values() for p in texts + fmus]
        root = Path(os.path.commonpath([str(p.parent) for p in every]))
        name = lambda p: p.relative_to(root).as_posix()  # noqa: E731
        return cls(root, {name(p): p.read_bytes() for p in every},
                   {name(s): [name(p) for p in t] for s, (t, _) in paths.items()},
                   {name(s): [name(p) for p in f] for s, (_, f) in paths.items()})

    def relative(self, ssd: Path) -> str:
        return Path(ssd).resolve().relative_to(self.root).as_posix()

    @property
    def digest(self) -> str:
        """One hash of every file and its name: the worker's folder is named by it."""
        h = hashlib.sha256()
        for name in sorted(self.files):
            h.update(name.encode() + b"\0" + sha256(self.files[name]).encode())
        return h.hexdigest()[:16]

    def scenario_hash(self, ssd: str) -> str:
        return sha256(b"".join(name.encode() + b"\0" + self.files[name]
                               for name in self.scenario_files[ssd]))

    def fmu_hashes(self, ssd: str, base: Path | None = None) -> dict[str, str]:
        """Each FMU of scenario `ssd` by its path (relative to `base`, the study file's
        folder, else to the bundle's root) and its SHA-256: two FMUs of one name in two
        folders are two entries, never one."""
        return {self.path_from(name, base): sha256(self.files[name])
                for name in self.scenario_fmus[ssd]}

    def all_fmu_hashes(self, base: Path | None = None) -> dict[str, str]:
        return {k: v for ssd in self.scenario_fmus for k, v in self.fmu_hashes(ssd, base).items()}

    def path_from(self, name: str, base: Path | None) -> str:
        if base is None:
            return name
        return Path(os.path.relpath(self.root / name, Path(base).resolve())).as_posix()

    def extract(self, parent: Path) -> Path:
        """Write the files under parent/cosim-bundle-DIGEST once; later calls (and other
        processes on the same machine) reuse it. Written to a temporary folder and renamed,
        so a folder that exists is complete."""
        target = Path(parent) / f"cosim-bundle-{self.digest}"
        if (target / MARKER).is_file():
            return target
        Path(parent).mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(prefix=".staging-", dir=parent))
        for name, data in self.files.items():
            (staging / name).parent.mkdir(parents=True, exist_ok=True)
            (staging / name).write_bytes(data)
        (staging / MARKER).write_text(self.digest)
        try:
            os.rename(staging, target)
        except OSError:  # another process got there first: theirs is complete
            shutil.rmtree(staging, ignore_errors=True)
        return target


def as_named(ssd: Path, source: str) -> Path:
    """A file an .ssd names, where its relative name puts it: `..` taken lexically and
    symbolic links not followed, so the bundle keeps the layout the .ssd names (with
    build/fmus a link elsewhere, resolving it put the FMUs outside that layout, and every
    run on a worker failed with "FMU not found")."""
    return Path(os.path.normpath(ssd.parent / source))


def _sources(ssd: Path, element: str) -> list[Path]:
    import xml.etree.ElementTree as ET

    root = ET.parse(ssd).getroot()
    return sorted({as_named(ssd, node.get("source"))
                   for node in root.iterfind(f".//ssd:{element}", NS)})


def parameter_sets(ssd: Path) -> list[Path]:
    return _sources(ssd, "ParameterBinding")


def component_sources(ssd: Path) -> list[Path]:
    return _sources(ssd, "Component")
