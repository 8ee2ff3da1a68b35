"""Builds every FMU of the project into build/fmus/ (what `make fmus` runs).

Each FMU carries in its resources the FMU side of `cosim`: the cores (tether with its
compiled kernel, adcs), the slave base class, and a requirements.txt with its third-party
needs (pythonfmu's convention, installed by `pythonfmu deploy`). So it runs where this
package is not installed.

Isolation in one process (hosts load many FMUs, from several builds, extract and delete
them as they like): the bundled copy of `cosim` is renamed `cosim_fmu_<digest>` and the
slave module `<script>_<digest>`, the digest (12 hex digits of SHA-256) taken over every
bundled source and the slave script. The imports of the copies are rewritten to that
name; the source tree is untouched. Two different FMUs, or two builds that differ in any
bundled source, so never share a module, and an installed `cosim` in the host is neither
used nor disturbed. Two copies of one FMU (same digest) extracted in two folders are kept
apart at instantiate by the shim (fmu_python.prepare).

Running in any host: the FMU's binary is the status shim (status_shim.c) in front of
pythonfmu's. The build records the interpreter that can run the FMU (fmu_python.py's
record of this python: libpython, home, site-packages) in resources/cosim_python.txt, and
ships fmu_python.py, which the shim uses to start and check that interpreter in a process
without Python.

FMI 3.0 twins: each FMU is also written as an FMI 3.0 co-simulation FMU, DIR/fmi3/NAME.fmu,
from the FMI 2 one just built (docs/fmi3.md): the same resources (bundle, slave module,
records, GUID), the same bridge into Python, the model description rewritten for FMI 3.0
(fmi3_description.py, from the slave class's FMI 2.0 one) and the FMI 3 entry library
(status_shim3.c over status_shim.c) in binaries/x86_64-linux.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import re
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path
from xml.etree import ElementTree

from pythonfmu import FmuBuilder

from cosim import native
from cosim.fmi import fmi3_description
from cosim.tether import kernel as tether_kernel

ROOT = Path(__file__).resolve().parents[3]
PACKAGE = ROOT / "src" / "cosim"
BASE_MODULES = ["__init__.py", "constants.py", "native.py", "vector.py", "fmi/__init__.py",
                "fmi/slave.py", "fmi/state_codec.py", "fmi/units.py"]
CORE_PACKAGES = ("tether", "adcs")  # bundled in every FMU (see above)
PINS = {"numpy": "numpy==2.4.6", "scipy": "scipy==1.17.1"}
# The C layer, one file per job: the entry library (the FMU's binary) and the bridge into
# Python share the reading of the FMU's files and the one decoder of resource URIs
C_LAYER = Path(__file__).parent
SHARED_SOURCES = [C_LAYER / "files.c", C_LAYER / "uri.c"]
SHIM_SOURCES = [C_LAYER / "status_shim.c", C_LAYER / "python_start.c",
                C_LAYER / "state_registry.c", *SHARED_SOURCES]
BRIDGE_SOURCES = [C_LAYER / "bridge.c", C_LAYER / "bridge_log.c", C_LAYER / "bridge_step.c",
                  *SHARED_SOURCES]
# The FMI 3 entry library: the FMI 2 one's files with COSIM_FMI3, its fmi2 functions hidden
SHIM3_SOURCES = [C_LAYER / "status_shim3.c", *SHIM_SOURCES]
FMI3_FOLDER = "fmi3"  # in the output folder
PLATFORM3 = "x86_64-linux"  # FMI 3.0's platform tuple
BRIDGE_BINARY = "cosim_bridge.so"  # the shim's default inner library (docs/fmi-bridge.md)
FMU_PYTHON = Path(__file__).with_name("fmu_python.py")  # the shim's Python half
PYTHON_RECORD = "cosim_python.txt"  # in resources: the interpreter the shim starts
GUID_RECORD = "cosim_guid.txt"  # in resources: the GUID the shim checks at instantiate
BUNDLE_PREFIX = "cosim_fmu_"  # as fmu_python.BUNDLE_PREFIX
PLATFORM = "linux64"
IMPORT_OF_COSIM = re.compile(r"^(\s*(?:from|import)\s+)cosim\b", re.MULTILINE)


@dataclass(frozen=True)
class FmuSpec:
    script: str  # in fmus/
    packages: tuple[str, ...]  # the core it wraps (documentation: all cores are bundled)
    requirements: tuple[str, ...] = ("numpy",)  # third-party needs, pinned by PINS


ADCS_NEEDS = ("numpy", "scipy")
FMUS = {
    "TetherSpacecraft": FmuSpec("tether_spacecraft.py", ("tether",)),
    "RfSensor": FmuSpec("rf_sensor.py", ("adcs",), ADCS_NEEDS),
    "PointingElectronics": FmuSpec("pointing_electronics.py", ("adcs",), ADCS_NEEDS),
    "PointingMechanism": FmuSpec("pointing_mechanism.py", ("adcs",), ADCS_NEEDS),
    "BoomMode": FmuSpec("boom_mode.py", ("adcs",), ADCS_NEEDS),
    "AttitudeControl": FmuSpec("attitude_control.py", ("adcs",), ADCS_NEEDS),
    "AttitudeRamp": FmuSpec("attitude_ramp.py", ()),
}


def bundled_sources() -> list[Path]:
    """The files of `cosim` every FMU carries (relative to src/cosim)."""
    files = [Path(module) for module in BASE_MODULES]
    for sub in CORE_PACKAGES:
        files += sorted(path.relative_to(PACKAGE) for path in (PACKAGE / sub).rglob("*")
                        if path.is_file() and "__pycache__" not in path.parts
                        and path.suffix not in (".so", ".tmp"))
    return files


def digest(script: Path) -> str:
    """Names the bundle: changes with any bundled source or the slave script."""
    hashed = hashlib.sha256()
    for relative in bundled_sources():
        hashed.update(str(relative).encode() + b"\0" + (PACKAGE / relative).read_bytes())
    hashed.update(b"script\0" + script.read_bytes())
    return hashed.hexdigest()[:12]


def rename_imports(text: str, package: str) -> str:
    return IMPORT_OF_COSIM.sub(lambda match: match.group(1) + package, text)


def copy_renamed(source: Path, target: Path, package: str) -> None:
    target.parent.mkdir(parents=True, exist_ok=True)
    if source.suffix == ".py":
        target.write_text(rename_imports(source.read_text(), package))
    else:
        shutil.copy2(source, target)


def python_record() -> str:
    """This interpreter's record, as the shim will read it (fmu_python.py's own output)."""
    return subprocess.run([sys.executable, "-I", str(FMU_PYTHON)], check=True,
                          capture_output=True, text=True).stdout


def stage(spec: FmuSpec, where: Path, script: Path) -> tuple[Path, list[Path]]:
    """The files of one FMU: its slave script and a copy of cosim, both renamed to the
    build's digest, requirements.txt, the Python record and the shim's Python half.
    Returns the staged script and the project files."""
    name = digest(script)
    package = where / f"{BUNDLE_PREFIX}{name}"
    for relative in bundled_sources():
        copy_renamed(PACKAGE / relative, package / relative, package.name)
    tether_kernel.build(package / "tether")  # _kernel-<hash of kernel.c and flags>.so
    staged_script = where / "script" / f"{script.stem}_{name}.py"
    copy_renamed(script, staged_script, package.name)
    requirements = where / "requirements.txt"
    requirements.write_text("".join(PINS[name] + "\n" for name in spec.requirements))
    record = where / PYTHON_RECORD
    record.write_text(python_record())
    helper = where / FMU_PYTHON.name
    shutil.copy2(FMU_PYTHON, helper)
    return staged_script, [package, requirements, record, helper]


def compile_shim(output: Path, time_reference: int | None = None,
                 event_reference: int | None = None,
                 arrays: list[tuple[int, list[int], bool]] = ()) -> Path:
    """The shim, against this Python's headers (for PyConfig's layout: the FMU needs this
    Python's major.minor); it calls libpython only through dlsym, so it loads anywhere.
    With `time_reference` (the value reference of time), the FMI 3 entry library (only its
    fmi3 functions exported); with `event_reference` too (that of `next_event_time`), one
    with Event Mode and early return at the announced events; with `arrays` (value
    reference, its components', settable), the Float64 arrays it reads (and, settable,
    writes) as their components."""
    include = sysconfig.get_paths()["include"]
    fmi3 = time_reference is not None
    face = ("-DCOSIM_FMI3", "-DEXPORT=", f"-DCOSIM_TIME_VR={time_reference}u") if fmi3 else ()
    if fmi3 and event_reference is not None:
        face += (f"-DCOSIM_NEXT_EVENT_VR={event_reference}u",)
    if fmi3 and arrays:  # rows {array, components..., settable} of status_shim3.c's ARRAYS
        face += ("-DCOSIM_ARRAYS=" + ",".join(
            "{" + ",".join(f"{r}u" for r in (array, *parts, int(settable))) + "}"
            for array, parts, settable in arrays),)
    return native.compile_library(SHIM3_SOURCES if fmi3 else SHIM_SOURCES, output,
                                  flags=("-fvisibility=hidden", *face, f"-I{include}"),
                                  libraries=("-ldl", "-lpthread"))


def compile_bridge(output: Path) -> Path:
    """cosim's bridge into Python: Python's headers, no link to libpython (the host has it,
    as for pythonfmu's binary)."""
    return native.compile_library(BRIDGE_SOURCES, output,
                                  flags=("-std=gnu11", "-flto", "-fvisibility=hidden", "-pthread",
                                         f"-I{sysconfig.get_paths()['include']}"),
                                  libraries=("-lm",))


def install_shim(fmu: Path, model_identifier: str, shim: Path, bridge: Path) -> None:
    """Put the status shim in front of the two bridges into Python: pythonfmu's binary
    becomes pythonfmu_export.so, cosim's is cosim_bridge.so, the shim takes the model
    identifier's name."""
    binary = f"binaries/{PLATFORM}/{model_identifier}.so"
    rewritten = fmu.with_suffix(".tmp")
    with zipfile.ZipFile(fmu) as source, zipfile.ZipFile(rewritten, "w",
                                                         zipfile.ZIP_DEFLATED) as target:
        guid = ElementTree.fromstring(source.read("modelDescription.xml")).get("guid")
        target.writestr(f"resources/{GUID_RECORD}", f"{guid}\n")
        for item in source.infolist():
            data = source.read(item)
            if item.filename == binary:
                target.writestr(f"binaries/{PLATFORM}/pythonfmu_export.so", data)
                target.write(bridge, f"binaries/{PLATFORM}/{BRIDGE_BINARY}")
                target.write(shim, binary)
            else:
                target.writestr(item, data)
    os.replace(rewritten, fmu)


def build(name: str, out_dir: Path, spec: FmuSpec | None = None,
          script_dir: Path = ROOT / "fmus") -> Path:
    """Build FMU `name` (a project FMU, or any script given with its spec)."""
    spec = spec or FMUS[name]
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=f"stage_{name}_") as tmp:
        script, files = stage(spec, Path(tmp), Path(script_dir) / spec.script)
        sys.path.insert(0, tmp)  # the builder imports the script, which imports the bundle
        # an instance of this FMU loaded in this process left modules of these names (the
        # bridge runs the slave here): the builder would import those, not the staged copy
        forget_bundle(files[0].name, script.stem)
        try:
            fmu = FmuBuilder.build_FMU(script, dest=out_dir / f"{name}.fmu",
                                       project_files=files, canGetAndSetFMUstate=True,
                                       canSerializeFMUstate=True)
        finally:
            sys.path.remove(tmp)
            forget_bundle(files[0].name, script.stem)
        install_shim(Path(fmu), name, compile_shim(Path(tmp) / "shim.so"),
                     compile_bridge(Path(tmp) / BRIDGE_BINARY))
        return Path(fmu)


def build_fmi3(fmu: Path, out_dir: Path) -> Path:
    """The FMI 3.0 twin of the FMI 2 FMU `fmu` (built by `build`), as out_dir/NAME.fmu:
    its resources and bridge as they are, its model description rewritten for FMI 3.0, the
    FMI 3 entry library as binaries/x86_64-linux/NAME.so. Nothing of pythonfmu's binaries
    (they speak FMI 2 only)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    target_path = out_dir / fmu.name
    with tempfile.TemporaryDirectory(prefix=f"stage3_{fmu.stem}_") as tmp:
        partial = Path(tmp) / fmu.name
        with zipfile.ZipFile(fmu) as source, zipfile.ZipFile(partial, "w",
                                                             zipfile.ZIP_DEFLATED) as target:
            fmi2 = ElementTree.fromstring(source.read("modelDescription.xml"))
            description = fmi3_description.model_description(fmi2)
            ElementTree.indent(description)
            target.writestr("modelDescription.xml", ElementTree.tostring(
                description, encoding="UTF-8", xml_declaration=True))
            identifier = description.find("CoSimulation").get("modelIdentifier")
            time = next(v for v in description.find("ModelVariables")
                        if v.get("causality") == "independent")
            event = fmi3_description.announcement(description)
            shim = compile_shim(Path(tmp) / "shim3.so", int(time.get("valueReference")),
                                None if event is None else int(event.get("valueReference")),
                                fmi3_description.arrays(description))
            target.write(shim, f"binaries/{PLATFORM3}/{identifier}.so")
            target.writestr(f"binaries/{PLATFORM3}/{BRIDGE_BINARY}",
                            source.read(f"binaries/{PLATFORM}/{BRIDGE_BINARY}"))
            for item in source.infolist():
                if item.filename.startswith("resources/"):
                    target.writestr(item, source.read(item))
        os.replace(partial, target_path)
    return target_path


def forget_bundle(package: str, module: str) -> None:
    """The builder imported the staged copies: drop them, their folder is going."""
    for loaded in [m for m in sys.modules if m == module or m.split(".")[0] == package]:
        del sys.modules[loaded]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "build" / "fmus")
    parser.add_argument("names", nargs="*", default=list(FMUS), help="FMUs to build (all)")
    args = parser.parse_args(argv)
    from fmpy.validation import validate_fmu

    failed = 0
    for name in args.names:
        fmu = build(name, args.out)
        for path in (fmu, build_fmi3(fmu, args.out / FMI3_FOLDER)):
            problems = validate_fmu(str(path))
            status = "valid" if not problems else "INVALID: " + "; ".join(problems)
            shown = path.relative_to(ROOT) if path.is_relative_to(ROOT) else path
            print(f"built {shown}: {status}")
            failed += bool(problems)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
