"""Scenarios as SSP 1.0 system structures (.ssd) with parameter sets (.ssv).

What this reads, and what libcosim reads from the same file:
- components: `ssd:Component name source` (FMU path relative to the .ssd), each with at
  most one `ssd:ParameterBinding source="x.ssv"` (names relative to the component);
- connections: `ssd:Connection startElement startConnector endElement endConnector`;
- `ssd:DefaultExperiment startTime stopTime`, with the OSP annotation
  `osp:FixedStepAlgorithm baseStepSize` (libcosim's step);
- per component `osp:StepSizeHint value`: the step that instance takes (default the base
  step). This master's macro step is the largest hint; an instance with a smaller one
  takes sub-steps within it.
- this master's own settings in an annotation of type `org.cosim.run` (libcosim ignores
  it): algorithm, extrapolation, output interval and the variables to record.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

NS = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
      "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
      "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
      "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
      "cosim": "urn:cosim:run-settings"}
RUN_ANNOTATION = "org.cosim.run"
OSP_ANNOTATION = "com.opensimulationplatform"


class ScenarioError(ValueError):
    """The scenario file is not usable: says what and where."""


@dataclass
class Component:
    name: str
    source: Path  # the FMU, resolved
    parameters: dict[str, float | int | bool] = field(default_factory=dict)
    step: float | None = None  # the step size hint


@dataclass
class Scenario:
    name: str
    path: Path
    components: dict[str, Component]
    connections: list[tuple[str, str, str, str]]
    start_time: float
    stop_time: float
    base_step: float
    algorithm: str = "jacobi"
    extrapolation: str = "zoh"
    output_interval: float | None = None
    outputs: list[tuple[str, str]] = field(default_factory=list)

    def step_of(self, name: str) -> float:
        return self.components[name].step or self.base_step

    @property
    def macro_step(self) -> float:
        return max(self.step_of(n) for n in self.components)

    def substeps(self) -> dict[str, int]:
        out = {}
        for name in self.components:
            ratio = self.macro_step / self.step_of(name)
            if abs(ratio - round(ratio)) > 1e-9 * ratio:
                raise ScenarioError(f"{self.path.name}: the step of {name} "
                                    f"({self.step_of(name)} s) does not divide the macro step "
                                    f"{self.macro_step} s")
            out[name] = round(ratio)
        return out


def _float(node: ET.Element, attribute: str, where: str, default: float | None = None) -> float:
    text = node.get(attribute)
    if text is None:
        if default is None:
            raise ScenarioError(f"{where}: missing attribute {attribute}")
        return default
    try:
        value = float(text)
    except ValueError:
        raise ScenarioError(f"{where}: {attribute}='{text}' is not a number") from None
    if not math.isfinite(value):
        raise ScenarioError(f"{where}: {attribute}='{text}' is not finite")
    return value


def read_parameter_set(path: Path) -> dict[str, float | int | bool]:
    if not path.is_file():
        raise ScenarioError(f"parameter set not found: {path}")
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as error:
        raise ScenarioError(f"{path.name}: not valid XML ({error})") from None
    values: dict[str, float | int | bool] = {}
    for parameter in root.iterfind("ssv:Parameters/ssv:Parameter", NS):
        name = parameter.get("name")
        if (node := parameter.find("ssv:Real", NS)) is not None:
            values[name] = _float(node, "value", f"{path.name}: {name}")
        elif (node := parameter.find("ssv:Integer", NS)) is not None:
            values[name] = int(node.get("value"))
        elif (node := parameter.find("ssv:Boolean", NS)) is not None:
            values[name] = node.get("value") == "true"
        else:
            raise ScenarioError(f"{path.name}: parameter {name} has no Real, Integer or "
                                "Boolean value")
    return values


def read_ssd(path: str | Path) -> Scenario:
    path = Path(path)
    if not path.is_file():
        raise ScenarioError(f"scenario not found: {path}")
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as error:
        raise ScenarioError(f"{path.name}: not valid XML ({error})") from None
    system = root.find("ssd:System", NS)
    if system is None:
        raise ScenarioError(f"{path.name}: no ssd:System")
    components = {}
    for node in system.iterfind("ssd:Elements/ssd:Component", NS):
        name = node.get("name")
        source = (path.parent / node.get("source", "")).resolve()
        parameters: dict = {}
        for binding in node.iterfind("ssd:ParameterBindings/ssd:ParameterBinding", NS):
            parameters |= read_parameter_set(path.parent / binding.get("source"))
        step = None
        for hint in node.iterfind("ssd:Annotations/ssc:Annotation/osp:StepSizeHint", NS):
            step = _float(hint, "value", f"{path.name}: {name} StepSizeHint")
        components[name] = Component(name, source, parameters, step)
    connections = []
    for node in system.iterfind("ssd:Connections/ssd:Connection", NS):
        connections.append((node.get("startElement"), node.get("startConnector"),
                            node.get("endElement"), node.get("endConnector")))
    experiment = root.find("ssd:DefaultExperiment", NS)
    if experiment is None:
        raise ScenarioError(f"{path.name}: no ssd:DefaultExperiment (start and stop time)")
    where = f"{path.name}: DefaultExperiment"
    algorithm = experiment.find("ssd:Annotations/ssc:Annotation/osp:Algorithm/"
                                "osp:FixedStepAlgorithm", NS)
    if algorithm is None:
        raise ScenarioError(f"{where}: no osp:FixedStepAlgorithm baseStepSize")
    scenario = Scenario(
        name=root.get("name", path.stem), path=path, components=components,
        connections=connections, start_time=_float(experiment, "startTime", where, 0.0),
        stop_time=_float(experiment, "stopTime", where),
        base_step=_float(algorithm, "baseStepSize", where))
    run = experiment.find("ssd:Annotations/ssc:Annotation/cosim:Run", NS)
    if run is not None:
        scenario.algorithm = run.get("algorithm", scenario.algorithm)
        scenario.extrapolation = run.get("extrapolation", scenario.extrapolation)
        if run.get("outputInterval") is not None:
            scenario.output_interval = _float(run, "outputInterval", where)
        for output in run.iterfind("cosim:Output", NS):
            element, _, variable = output.get("variable", "").partition(".")
            scenario.outputs.append((element, variable))
    return scenario
