"""Co-simulation of a tethered-payload deployment and an antenna pointing loop.

The Python API (cosim.api) is importable from here: `cosim.run`, `cosim.run_study`,
`cosim.pack`, `cosim.RunSettings`, `cosim.Result` and the exceptions (cosim.errors). It
is imported on first use, so that `import cosim` (and the command line's --help) stays
light: numpy, FMPy and lxml load when a run needs them.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

__version__ = "0.1.0"

_API = ("run", "run_study", "pack", "open_scenario", "RunSettings", "Result", "StudyResult",
        "Unit")
_ERRORS = ("CosimError", "ScenarioError", "ParameterError", "FmuError")
_OTHER_ERRORS = {"StudyError": "cosim.studies.study", "PackError": "cosim.scenarios.pack"}
__all__ = ["CosimError", "FmuError", "PackError", "ParameterError", "Result", "RunSettings",
           "ScenarioError", "StudyError", "StudyResult", "Unit", "__version__",
           "open_scenario", "pack", "run", "run_study"]

if TYPE_CHECKING:
    from cosim.api import (
        Result,
        RunSettings,
        StudyResult,
        Unit,
        open_scenario,
        pack,
        run,
        run_study,
    )
    from cosim.errors import CosimError, FmuError, ParameterError, ScenarioError
    from cosim.scenarios.pack import PackError
    from cosim.studies.study import StudyError


def __getattr__(name: str):
    import importlib

    if name in _API:
        return getattr(importlib.import_module("cosim.api"), name)
    if name in _ERRORS:
        return getattr(importlib.import_module("cosim.errors"), name)
    if name in _OTHER_ERRORS:
        return getattr(importlib.import_module(_OTHER_ERRORS[name]), name)
    raise AttributeError(f"module 'cosim' has no attribute '{name}'")
