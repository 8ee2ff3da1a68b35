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
  from the intermediate-update callback, and there is none;
- a vector quantity (three Real variables `NAME_1`, `NAME_2`, `NAME_3` of one causality,
  variability, initial and unit, such as the torque, the body rates, the payload's
  position in LVLH, B's inertia) is also a Float64 array `NAME` with
  `<Dimension start="3"/>`, value references after time's; the face reads and writes it as
  the three scalars (`arrays`): one storage under two names, so a get of either gives the
  same bits and a set of either sets both. An output array's dependencies are its
  components'; an input or parameter array has its components' start values, and every
  unknown that depends on a component depends on the array too. The scalars stay: they
  are what the scenarios connect.
"""

from __future__ import annotations

from xml.etree.ElementTree import Element, SubElement

from cosim.fmi.units import unit_definitions

TYPES = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean"}
SIZE = 3  # an array's length: the vectors here are three-dimensional
ARRAY_SAME = ("causality", "variability", "initial")  # its components' alike, and theirs
SETTABLE = ("input", "parameter")  # an array of these is set as its components
ARRAY_TYPE_SAME = ("unit", "displayUnit", "quantity")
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
    variables = SubElement(root, "ModelVariables")
    reference_of = model_variables(fmi2, variables)
    vectors = array_variables(fmi2, variables)
    model_structure(fmi2, SubElement(root, "ModelStructure"), reference_of, vectors)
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


def vector_groups(fmi2: Element) -> dict[str, list[Element]]:
    """The vector quantities: name -> its three FMI 2 ScalarVariables (outputs, inputs or
    parameters), in order."""
    by_name = {v.get("name"): v for v in fmi2.find("ModelVariables")}
    groups: dict[str, list[Element]] = {}
    for name, variable in by_name.items():
        if not name.endswith("_1") or variable.get("causality") not in ("output", *SETTABLE):
            continue
        base = name[:-2]
        parts = [by_name.get(f"{base}_{k}") for k in range(1, SIZE + 1)]
        if by_name.get(f"{base}_{SIZE + 1}") is not None or any(
                p is None or p[0].tag != "Real"
                or any(p.get(k) != variable.get(k) for k in ARRAY_SAME)
                or any(p[0].get(k) != variable[0].get(k) for k in ARRAY_TYPE_SAME)
                for p in parts):
            continue
        if base in by_name:
            raise DescriptionError(f"{base}: the array of {name}... has the name of a "
                                   "variable")
        groups[base] = parts
    return groups


def array_variables(fmi2: Element, node: Element) -> dict[str, tuple[str, list[str], bool]]:
    """The arrays, after the variables and time; returns name -> (its value reference, its
    components' value references, settable: an input or a parameter). The output arrays
    come first (they were the only ones: their value references stay), each kind in the
    FMI 2 order."""
    last = max(int(v.get("valueReference")) for v in node)
    arrays: dict[str, tuple[str, list[str], bool]] = {}
    groups = sorted(vector_groups(fmi2).items(),
                    key=lambda group: group[1][0].get("causality") in SETTABLE)
    for offset, (base, parts) in enumerate(groups, start=1):
        first = parts[0]
        settable = first.get("causality") in SETTABLE
        names = ", ".join(p.get("name") for p in parts)
        storage = " (one storage with them: setting either name sets both)" if settable else ""
        element = SubElement(node, "Float64", name=base, valueReference=str(last + offset),
                             description=f"{names} as one array, in that order{storage} ("
                             f"{first.get('name')}: {first.get('description')})")
        for key in ARRAY_SAME:
            if first.get(key) is not None:
                element.set(key, first.get(key))
        starts = [p[0].get("start") for p in parts]
        if all(start is not None for start in starts):  # FMI 3: one start per element
            element.set("start", " ".join(starts))
        elif settable:
            raise DescriptionError(f"{base}: an input or parameter array needs its "
                                   "components' start values")
        for key in ARRAY_TYPE_SAME:
            if first[0].get(key) is not None:
                element.set(key, first[0].get(key))
        SubElement(element, "Dimension", start=str(SIZE))
        arrays[base] = (str(last + offset), [p.get("valueReference") for p in parts],
                        settable)
    return arrays


def arrays(description: Element) -> list[tuple[int, list[int], bool]]:
    """An FMI 3 description's arrays: (value reference, its components' value references,
    settable), as the face maps them (components are NAME_1, NAME_2, ... by the rule
    above; settable: an input or a parameter)."""
    variables = list(description.find("ModelVariables"))
    reference = {v.get("name"): int(v.get("valueReference")) for v in variables}
    return [(int(v.get("valueReference")),
             [reference[f"{v.get('name')}_{k}"]
              for k in range(1, int(v.find("Dimension").get("start")) + 1)],
             v.get("causality") in SETTABLE)
            for v in variables if v.find("Dimension") is not None]


def model_structure(fmi2: Element, node: Element, reference_of: dict[int, str],
                    vectors: dict[str, tuple[str, list[str], bool]]) -> None:
    structure = fmi2.find("ModelStructure")
    # an input or parameter array: what depends on one of its components depends on it
    settable = {component: reference for reference, components, is_settable
                in vectors.values() if is_settable for component in components}
    for fmi2_list, fmi3_tag in (("Outputs", "Output"), ("InitialUnknowns", "InitialUnknown")):
        unknowns = structure.find(fmi2_list)
        listed: dict[str, Element] = {}
        for unknown in (unknowns if unknowns is not None else []):
            reference = reference_of[int(unknown.get("index"))]
            element = listed[reference] = SubElement(node, fmi3_tag, valueReference=reference)
            dependencies = unknown.get("dependencies")
            if dependencies is not None:  # absent: depends on all; empty: on none
                element.set("dependencies", " ".join(reference_of[int(i)]
                                                     for i in dependencies.split()))
                if unknown.get("dependenciesKind") is not None:
                    element.set("dependenciesKind", unknown.get("dependenciesKind"))
                with_arrays(element, settable)
        for reference, components, _ in vectors.values():
            if all(c in listed for c in components):
                array_unknown(node, fmi3_tag, reference, [listed[c] for c in components])


def with_arrays(element: Element, settable: dict[str, str]) -> None:
    """An unknown's dependencies with the input and parameter arrays whose components are
    among them: of the kind their components there agree on, else `dependent`."""
    on = element.get("dependencies").split()
    kinds = element.get("dependenciesKind")
    of = kinds.split() if kinds is not None else [None] * len(on)
    added: dict[str, set] = {}
    for dependency, kind in zip(on, of, strict=True):
        if dependency in settable:
            added.setdefault(settable[dependency], set()).add(kind)
    if not added:
        return
    pairs = sorted([*zip(on, of, strict=True),
                    *((array, next(iter(k)) if len(k) == 1 else "dependent")
                      for array, k in added.items())], key=lambda pair: int(pair[0]))
    element.set("dependencies", " ".join(d for d, _ in pairs))
    if kinds is not None:
        element.set("dependenciesKind", " ".join(k for _, k in pairs))


def array_unknown(node: Element, tag: str, reference: str, components: list[Element]) -> None:
    """An array's Output or InitialUnknown: on what any of its components depends on (all,
    if one depends on all); of the kind its components agree on, else `dependent`."""
    element = SubElement(node, tag, valueReference=reference)
    if any(c.get("dependencies") is None for c in components):
        return
    with_kinds = all(c.get("dependenciesKind") is not None for c in components)
    kinds: dict[str, set[str]] = {}
    for component in components:
        on = component.get("dependencies").split()
        of = component.get("dependenciesKind").split() if with_kinds else on
        for dependency, kind in zip(on, of, strict=True):
            kinds.setdefault(dependency, set()).add(kind)
    order = sorted(kinds, key=int)
    element.set("dependencies", " ".join(order))
    if with_kinds:
        element.set("dependenciesKind", " ".join(
            next(iter(kinds[d])) if len(kinds[d]) == 1 else "dependent" for d in order))
