"""The FMI 3.0 model description of an FMU, written from its FMI 2.0 twin's.

The FMI 2.0 description is the slave class's own (`CosimSlave.to_xml`, as the build writes
it into the FMI 2 FMU), so both standards describe one class: the same variables, value
references, causalities, variabilities, initials, start values, units and dependencies.
What FMI 3.0 (chapter 2.4 of the standard) says differently is mapped here, element by
element:

- `guid` is `instantiationToken` (the shim checks it at instantiate, as the GUID in FMI 2);
- a ScalarVariable with its Real, Integer or Boolean child is one Float64, Int32 or
  Boolean element carrying the child's start, unit and displayUnit;
- ModelStructure lists `Output` and `InitialUnknown` elements by value reference, and
  their dependencies by value reference (FMI 2 counts variables from 1 in document order);
- FMI 3.0 wants exactly one independent variable: `time`, in s, with the value reference
  after the slave's last, which the FMI 3 face serves from the slave's communication point
  (the build compiles the reference into it);
- `CoSimulation` says what the FMI 3 face does: FMU states and their serialization, any
  step size, no intermediate update; Event Mode and early return (`hasEventMode`,
  `mightReturnEarlyFromDoStep`) where the FMU announces its events by the `next_event_time`
  output (docs/fmi-contract.md), which the face reads for both. Never
  `canReturnEarlyAfterIntermediateUpdate`: that is an early return the importer asks for
  from the intermediate-update callback, and there is none.
"""

from __future__ import annotations

from xml.etree.ElementTree import Element, SubElement

from cosim.fmi.units import unit_definitions

TYPES = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean"}
ANNOUNCEMENT = "next_event_time"  # docs/fmi-contract.md, "Announced events"
ROOT_KEPT = ("modelName", "description", "author", "version", "copyright", "license",
             "generationTool", "generationDateAndTime", "variableNamingConvention")
VARIABLE_KEPT = ("name", "valueReference", "description", "causality", "variability",
                 "initial")
TYPE_KEPT = ("start", "unit", "displayUnit", "min", "max", "nominal", "quantity")
CO_SIMULATION = {
    "needsExecutionTool": "true",  # Python (docs/fmu-hosting.md)
    "canBeInstantiatedOnlyOncePerProcess": "false",
    "canGetAndSetFMUState": "true",
    "canSerializeFMUState": "true",
    "canHandleVariableCommunicationStepSize": "true",
    "canReturnEarlyAfterIntermediateUpdate": "false",
    "providesIntermediateUpdate": "false",
}


class DescriptionError(ValueError):
    """The FMI 2.0 description holds something the FMI 3 face cannot describe."""


def model_description(fmi2: Element) -> Element:
    """The FMI 3.0 `fmiModelDescription` of the FMU that `fmi2` (an FMI 2.0 one) describes."""
    if fmi2.get("fmiVersion") != "2.0":
        raise DescriptionError(f"not an FMI 2.0 model description: {fmi2.get('fmiVersion')}")
    root = Element("fmiModelDescription", fmiVersion="3.0")
    for key in ROOT_KEPT:
        if fmi2.get(key) is not None:
            root.set(key, fmi2.get(key))
    root.set("instantiationToken", fmi2.get("guid"))
    co_simulation = fmi2.find("CoSimulation")
    events = "true" if announcement(fmi2) is not None else "false"
    SubElement(root, "CoSimulation", modelIdentifier=co_simulation.get("modelIdentifier"),
               **CO_SIMULATION, hasEventMode=events, mightReturnEarlyFromDoStep=events)
    used = {unit.get("name") for unit in fmi2.iter("Unit")} | {"s"}  # "s": the time's
    root.append(unit_definitions(used))  # the same elements in FMI 3.0
    log_categories(fmi2, root)
    experiment = fmi2.find("DefaultExperiment")
    if experiment is not None:
        root.append(experiment)
    reference_of = model_variables(fmi2, SubElement(root, "ModelVariables"))
    model_structure(fmi2, SubElement(root, "ModelStructure"), reference_of)
    return root


def announcement(description: Element) -> Element | None:
    """The output announcing the FMU's next event (FMI 2 or 3 description), or None."""
    for variable in description.find("ModelVariables"):
        if variable.get("name") == ANNOUNCEMENT and variable.get("causality") == "output":
            return variable
    return None


def log_categories(fmi2: Element, root: Element) -> None:
    categories = fmi2.find("LogCategories")
    if categories is None:
        return
    node = SubElement(root, "LogCategories")
    for category in categories:
        attributes = dict(category.attrib)
        if "description" in attributes:  # "...with fmi2Warning status." and so on
            attributes["description"] = attributes["description"].replace("fmi2", "fmi3")
        SubElement(node, "Category", attributes)


def model_variables(fmi2: Element, node: Element) -> dict[int, str]:
    """The variables, in the FMI 2 order; returns FMI 2's index (from 1) -> value reference."""
    reference_of: dict[int, str] = {}
    variables = fmi2.find("ModelVariables")
    last = max((int(v.get("valueReference")) for v in variables), default=-1)
    SubElement(node, "Float64", name="time", valueReference=str(last + 1),
               causality="independent", variability="continuous", unit="s",
               description="simulation time, the independent variable")
    for index, variable in enumerate(variables, start=1):
        typed = variable[0]
        if typed.tag not in TYPES:
            raise DescriptionError(f"{variable.get('name')}: an FMI 2 {typed.tag} has no "
                                   "FMI 3 face here (only Real, Integer and Boolean)")
        element = SubElement(node, TYPES[typed.tag])
        for key in VARIABLE_KEPT:
            if variable.get(key) is not None:
                element.set(key, variable.get(key))
        for key in TYPE_KEPT:
            if typed.get(key) is not None:
                element.set(key, typed.get(key))
        reference_of[index] = variable.get("valueReference")
    return reference_of


def model_structure(fmi2: Element, node: Element, reference_of: dict[int, str]) -> None:
    structure = fmi2.find("ModelStructure")
    for fmi2_list, fmi3_tag in (("Outputs", "Output"), ("InitialUnknowns", "InitialUnknown")):
        unknowns = structure.find(fmi2_list)
        for unknown in (unknowns if unknowns is not None else []):
            element = SubElement(node, fmi3_tag,
                                 valueReference=reference_of[int(unknown.get("index"))])
            dependencies = unknown.get("dependencies")
            if dependencies is not None:  # absent: depends on all; empty: on none
                element.set("dependencies", " ".join(reference_of[int(i)]
                                                     for i in dependencies.split()))
                if unknown.get("dependenciesKind") is not None:
                    element.set("dependenciesKind", unknown.get("dependenciesKind"))
