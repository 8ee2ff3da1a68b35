"""Runs an SSP scenario with this project's master: loads the FMUs, checks every name and
parameter before anything runs, and returns the recorded columns and the run's settings."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from cosim.master.instance import FmuInstance, model_description
from cosim.master.master import Master, MasterSettings
from cosim.master.system import Connection, System
from cosim.ssp import Scenario, ScenarioError, read_ssd


def check_scenario(scenario: Scenario, overrides: dict[str, dict[str, float]]) -> None:
    """Every FMU exists, every parameter and recorded variable is known: before any run."""
    for name, comp in scenario.components.items():
        if not comp.source.is_file():
            raise ScenarioError(f"FMU not found: {comp.source} (component {name}; "
                                "`make fmus` builds the project's FMUs)")
    for name in overrides:
        if name not in scenario.components:
            raise ScenarioError(f"--set: no component '{name}' in {scenario.path.name}")
    for name, comp in scenario.components.items():
        variables = {v.name: v for v in model_description(str(comp.source)).modelVariables}
        for param in {**comp.parameters, **overrides.get(name, {})}:
            v = variables.get(param)
            if v is None or v.causality not in ("parameter", "input"):
                raise ScenarioError(f"unknown parameter {name}.{param}")
    for element, variable in scenario.outputs:
        if element not in scenario.components:
            raise ScenarioError(f"output {element}.{variable}: no component '{element}'")


def build_system(scenario: Scenario, overrides: dict[str, dict[str, float]] | None = None,
                 ) -> System:
    overrides = overrides or {}
    check_scenario(scenario, overrides)
    instances = {}
    try:
        for name, comp in scenario.components.items():
            instances[name] = FmuInstance(comp.source, name)
        connections = [Connection(*c) for c in scenario.connections]
        system = System(instances, connections)
    except (KeyError, ValueError) as error:
        for inst in instances.values():
            inst.free()
        raise ScenarioError(str(error).strip("'\"")) from None
    return system


def run(path: str | Path, stop_time: float | None = None,
        overrides: dict[str, dict[str, float]] | None = None, algorithm: str | None = None,
        progress: Callable[[Scenario, float], Callable[[float], bool]] | None = None,
        ) -> tuple[dict, dict]:
    """Run the scenario. `progress(scenario, stop_time)`, called once everything is set up
    and checked, returns the per-step callback (False from it stops the run)."""
    scenario = read_ssd(path)
    overrides = overrides or {}
    system = build_system(scenario, overrides)
    try:
        settings = MasterSettings(macro_step=scenario.macro_step,
                                  algorithm=algorithm or scenario.algorithm,
                                  extrapolation=scenario.extrapolation,
                                  substeps=scenario.substeps())
        master = Master(system, settings)
        system.initialize({name: comp.parameters | overrides.get(name, {})
                           for name, comp in scenario.components.items()})
        stop = stop_time or scenario.stop_time
        master.check_run(stop, scenario.outputs, scenario.output_interval, scenario.start_time)
        on_step = progress(scenario, stop) if progress is not None else None
        columns, metadata = master.run(stop, scenario.outputs, scenario.output_interval,
                                       scenario.start_time, on_step)
    except (ValueError, KeyError) as error:
        raise ScenarioError(str(error).strip("'\"")) from None
    finally:
        system.free()
    metadata |= {"scenario": str(scenario.path), "overrides": overrides}
    return columns, metadata
