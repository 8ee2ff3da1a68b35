"""Builds every FMU of the project into build/fmus/ (what `make fmus` runs).

Each FMU carries in its resources the FMU side of `cosim`, the same for every FMU: the
cores (tether with its compiled kernel, adcs), the slave base class, and a
requirements.txt with its third-party needs (pythonfmu's convention, installed by
`pythonfmu deploy`). So it runs where this package is not installed.

Why the same set everywhere: a process imports the package `cosim` once, from whichever
FMU it loads first. Had the ramp FMU carried only its own part, an rf sensor loaded next
in the same host would find no `cosim.adcs` (seen in libcosim: fmi2Fatal, then a crash).
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import sysconfig
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path

from pythonfmu import FmuBuilder

from cosim import native
from cosim.tether import kernel as tether_kernel

ROOT = Path(__file__).resolve().parents[3]
PACKAGE = ROOT / "src" / "cosim"
BASE_MODULES = ["__init__.py", "constants.py", "native.py", "vector.py", "fmi/__init__.py",
                "fmi/slave.py", "fmi/units.py"]
CORE_PACKAGES = ("tether", "adcs")  # bundled in every FMU (see above)
PINS = {"numpy": "numpy==2.4.6", "scipy": "scipy==1.17.1"}
SHIM_SOURCE = Path(__file__).with_name("status_shim.c")
BRIDGE_SOURCE = Path(__file__).with_name("bridge.c")
BRIDGE_BINARY = "cosim_bridge.so"  # the shim's default inner library (docs/fmi-bridge.md)
PLATFORM = "linux64"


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


def stage(spec: FmuSpec, where: Path) -> list[Path]:
    """The project files of one FMU: a trimmed copy of cosim, and requirements.txt."""
    package = where / "cosim"
    for module in BASE_MODULES:
        (package / module).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(PACKAGE / module, package / module)
    for sub in CORE_PACKAGES:
        shutil.copytree(PACKAGE / sub, package / sub,
                        ignore=shutil.ignore_patterns("__pycache__", "*.so", "*.tmp"))
    tether_kernel.build(package / "tether" / tether_kernel.LIBRARY.name)
    requirements = where / "requirements.txt"
    requirements.write_text("".join(PINS[name] + "\n" for name in spec.requirements))
    return [package, requirements]


def compile_shim(output: Path) -> Path:
    return native.compile_library(SHIM_SOURCE, output, flags=("-fvisibility=hidden",),
                                  libraries=("-ldl",))


def compile_bridge(output: Path) -> Path:
    """cosim's bridge into Python: Python's headers, no link to libpython (the host has it,
    as for pythonfmu's binary)."""
    return native.compile_library(BRIDGE_SOURCE, output,
                                  flags=("-std=gnu11", "-fvisibility=hidden", "-pthread",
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
        files = stage(spec, Path(tmp))
        sys.path.insert(0, tmp)  # the builder imports the script, which imports cosim
        try:
            fmu = FmuBuilder.build_FMU(Path(script_dir) / spec.script,
                                       dest=out_dir / f"{name}.fmu", project_files=files,
                                       canGetAndSetFMUstate=True)
        finally:
            sys.path.remove(tmp)
        install_shim(Path(fmu), name, compile_shim(Path(tmp) / "shim.so"),
                     compile_bridge(Path(tmp) / BRIDGE_BINARY))
        return Path(fmu)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "build" / "fmus")
    parser.add_argument("names", nargs="*", default=list(FMUS), help="FMUs to build (all)")
    args = parser.parse_args(argv)
    from fmpy.validation import validate_fmu

    failed = 0
    for name in args.names:
        path = build(name, args.out)
        problems = validate_fmu(str(path))
        status = "valid" if not problems else "INVALID: " + "; ".join(problems)
        print(f"built {path.relative_to(ROOT) if path.is_relative_to(ROOT) else path}: {status}")
        failed += bool(problems)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
