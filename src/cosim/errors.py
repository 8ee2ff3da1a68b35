"""The project's exceptions for bad input and failed runs, one type per kind, all under
`CosimError`. Each message is the one line the command line prints after `cosim: ` (it
names the command line's options, --set and --stop-time, where the value came from one).

    CosimError
    ├── ScenarioError    the scenario (.ssd, .ssp, .ssv, an FMU archive) is not usable,
    │   │                or an FMU refuses the set-up (exit status 2 on the command line)
    │   └── ParameterError  a value given to a run: an unknown parameter, one of the
    │                    wrong type, a stop time or setting out of range (status 2)
    ├── StudyError       the study file is not usable (status 2; cosim.studies.study)
    ├── PackError        the scenario cannot be packed (status 2; cosim.scenarios.pack)
    └── FmuError         an FMU failed during the run, after its first step (status 3);
                         carries the results recorded up to the failure

ScenarioError, ParameterError, StudyError and PackError are ValueErrors too.
"""

from __future__ import annotations

from typing import Any


class CosimError(Exception):
    """Any refusal or failure of this package's API: str() is one line."""


class ScenarioError(CosimError, ValueError):
    """The scenario file is not usable: says what and where."""


class ParameterError(ScenarioError):
    """A value given to a run is refused (an override, the stop time, a setting)."""


class FmuError(CosimError):
    """An FMU failed after the run's first step. `result` holds what was recorded up to
    the failure (its metadata say `failed`: the time, the instance, the FMU's message)."""

    def __init__(self, message: str, result: Any = None):
        super().__init__(message)
        self.result = result
