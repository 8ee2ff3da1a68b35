"""`cosim pack SCENARIO.ssd`: one SSP 1.0 archive (.ssp) that any SSP tool can run.

The archive holds `SystemStructure.ssd` (the scenario, its sources rewritten), the FMUs
under `resources/` (one file per distinct FMU, named after it) and the parameter sets
under `resources/` too, keeping their paths below the scenario's folder. Every parameter
set is renamed after the scenario: SSP names the sets a component's bindings form, and a
tool applies one name (ecos: `--parameterSet pointing`), so one name applies them all.
Two things are added for other tools: each Component's `type`
(application/x-fmu-sharedlibrary, SSP's default, written out) and, first in the System's
annotations, OMSimulator's own with the base step (see OMS_ANNOTATION). Nothing else
changes: elements, connections, values, the default experiment and the annotations
(OSP's and this master's) are copied as they are. The scenario is checked first (it must
read as this master reads it, and every FMU and parameter set must exist), and the
archive is written through cosim.results.atomic_path (a random temporary name, mode 0644,
fsync, rename), so a failure leaves no partial file.
"""

from __future__ import annotations

import argparse
import sys
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path, PurePosixPath

from cosim.errors import CosimError

# cosim.ssp (lxml) and cosim.results (numpy) are imported when packing, not for --help

SYSTEM_STRUCTURE = "SystemStructure.ssd"  # the name SSP 1.0 gives the archive's root
RESOURCES = PurePosixPath("resources")
FMU_TYPE = "application/x-fmu-sharedlibrary"  # SSP's default, written out: tools differ
# OMSimulator's own annotation, read by name with these prefixes (pugixml knows no
# namespaces): the System's first ssc:Annotation, of type org.openmodelica, holding
# oms:Annotations/oms:SimulationInformation/oms:FixedStepMaster (its fixed-step master
# "oms-ma") with the step. Without it OMSimulator finds no system type and loads nothing.
OMS_NAMESPACE = "https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd"
OMS_ANNOTATION = "org.openmodelica"


class PackError(CosimError, ValueError):
    """The scenario cannot be packed: says what."""


def archive_name(source: Path, scenario_folder: Path, taken: dict[str, Path]) -> str:
    """The archive path of a file a scenario refers to: below resources/, its path below
    the scenario's folder when it is there, else its name (made unique)."""
    try:
        relative = PurePosixPath(source.relative_to(scenario_folder).as_posix())
    except ValueError:
        relative = PurePosixPath(source.name)
    if ".." in relative.parts:
        relative = PurePosixPath(source.name)
    name, k = str(RESOURCES / relative), 1
    while name in taken and taken[name] != source:
        k += 1
        name = str(RESOURCES / relative.with_stem(f"{relative.stem}_{k}"))
    taken[name] = source
    return name


def renamed_parameter_set(source: Path, name: str) -> bytes:
    try:
        tree = ET.parse(source)
    except ET.ParseError as error:
        raise PackError(f"{source.name}: not valid XML ({error})") from None
    tree.getroot().set("name", name)
    return ET.tostring(tree.getroot(), encoding="UTF-8", xml_declaration=True)


def add_omsimulator_step(system: ET.Element, base_step: float, ns: dict[str, str]) -> None:
    """The base step as OMSimulator reads it, first among the System's annotations (SSP
    puts ssd:Annotations last in a System)."""
    annotations = system.find("ssd:Annotations", ns)
    if annotations is None:
        annotations = ET.SubElement(system, f"{{{ns['ssd']}}}Annotations")
    for old in annotations.findall("ssc:Annotation", ns):
        if old.get("type") == OMS_ANNOTATION:
            annotations.remove(old)
    annotation = ET.Element(f"{{{ns['ssc']}}}Annotation", type=OMS_ANNOTATION)
    information = ET.SubElement(ET.SubElement(annotation, f"{{{OMS_NAMESPACE}}}Annotations"),
                                f"{{{OMS_NAMESPACE}}}SimulationInformation")
    ET.SubElement(information, f"{{{OMS_NAMESPACE}}}FixedStepMaster", description="oms-ma",
                  stepSize=repr(float(base_step)))
    annotations.insert(0, annotation)


HOSTS = ("any", "omsimulator")


def move_step_hints_to_run_settings(root: ET.Element, ns: dict[str, str]) -> list[str]:
    """OMSimulator refuses a Component that has annotations ("Wrong xml schema detected.
    Unexpected tag ssd:Annotations", v3.0.0): each Component's osp:StepSizeHint goes into
    this master's cosim:Run, as cosim:StepSizeHint component value (this master reads it
    there; OMSimulator and ecos step every FMU at the base step). Returns the components
    moved."""
    run = root.find("ssd:DefaultExperiment/ssd:Annotations/ssc:Annotation/cosim:Run", ns)
    moved = []
    for component in root.iter(f"{{{ns['ssd']}}}Component"):
        annotations = component.find("ssd:Annotations", ns)
        if annotations is None:
            continue
        other = [str(a.get("type")) for a in annotations.findall("ssc:Annotation", ns)
                 if a.find("osp:StepSizeHint", ns) is None]
        if other or run is None:
            why = (f"annotations of type {', '.join(other)}" if other else
                   "step-size hints and the scenario no org.cosim.run annotation to keep them")
            raise PackError(f"component {component.get('name')} has {why}: OMSimulator "
                            "refuses annotated components, and this pack cannot move them")
        for hint in annotations.iterfind("ssc:Annotation/osp:StepSizeHint", ns):
            ET.SubElement(run, f"{{{ns['cosim']}}}StepSizeHint",
                          component=component.get("name"), value=hint.get("value"))
            moved.append(component.get("name"))
        component.remove(annotations)
    return moved


def pack(ssd: Path, output: Path, host: str = "any") -> Path:
    """Writes the archive of scenario `ssd` to `output`; returns it. host "omsimulator":
    the components' step-size hints kept in this master's run settings instead, since
    OMSimulator refuses annotated components."""
    from cosim.fmu_archive import ArchiveError, check_fmu
    from cosim.results import atomic_path
    from cosim.ssp import NS, ScenarioError, read_ssd

    ssd = Path(ssd)
    try:
        scenario = read_ssd(ssd)  # the checks this master applies before a run
        tree = ET.parse(ssd)
    except (ScenarioError, ET.ParseError) as error:
        raise PackError(str(error)) from None
    for prefix, uri in (NS | {"oms": OMS_NAMESPACE}).items():
        ET.register_namespace(prefix, uri)
    for component in tree.getroot().iter(f"{{{NS['ssd']}}}Component"):
        component.set("type", component.get("type") or FMU_TYPE)
    if host == "omsimulator":
        move_step_hints_to_run_settings(tree.getroot(), NS)
    add_omsimulator_step(tree.getroot().find("ssd:System", NS), scenario.base_step, NS)
    folder = ssd.resolve().parent
    members: dict[str, Path] = {}
    references = [(node, "source") for node in tree.getroot().iter(f"{{{NS['ssd']}}}Component")]
    references += [(node, "source")
                   for node in tree.getroot().iter(f"{{{NS['ssd']}}}ParameterBinding")
                   if node.get("source")]
    for node, attribute in references:
        source = (folder / node.get(attribute, "")).resolve()
        if not source.is_file():
            what = node.get("name") or node.tag.rpartition("}")[2]
            raise PackError(f"{ssd.name}: {what} refers to {source}, which does not exist")
        if node.tag == f"{{{NS['ssd']}}}Component":
            try:  # packed for any platform: binaries/ is asked for, not this one's
                check_fmu(source, here=False)
            except ArchiveError as error:
                raise PackError(f"{error} (component {node.get('name')})") from None
        node.set(attribute, archive_name(source, folder, members))
    set_name = tree.getroot().get("name") or ssd.stem
    output = Path(output)
    if not output.parent.is_dir():
        raise PackError(f"output folder {output.parent} does not exist")
    try:  # the project's one writer: a random O_EXCL name, never a planted symlink
        with atomic_path(output) as temporary, zipfile.ZipFile(
                temporary, "w", zipfile.ZIP_DEFLATED) as archive:
            archive.writestr(SYSTEM_STRUCTURE,
                             ET.tostring(tree.getroot(), encoding="UTF-8", xml_declaration=True))
            for name, source in members.items():
                if source.suffix == ".ssv":
                    archive.writestr(name, renamed_parameter_set(source, set_name))
                else:
                    archive.write(source, name)
    except OSError as error:
        raise PackError(f"cannot write {output}: {error.strerror or error}") from None
    return output


def run(args: argparse.Namespace) -> int:
    scenario = Path(args.scenario)
    output = Path(args.output) if args.output else Path(scenario.stem + ".ssp")
    from cosim import api  # the command is a thin layer over the API

    try:
        written = api.pack(scenario, output, args.host)
    except CosimError as error:
        print(f"cosim pack: {error}", file=sys.stderr)
        return 2
    with zipfile.ZipFile(written) as archive:
        count = len(archive.namelist())
    print(f"wrote {written} ({count} files: {SYSTEM_STRUCTURE} and its resources)")
    if args.host == "omsimulator":
        print("for OMSimulator: the components' step sizes are kept in the run settings "
              "(org.cosim.run); OMSimulator steps every FMU at the base step, this master "
              "keeps them")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "pack", help="pack a scenario (.ssd) with its FMUs and parameter sets into one .ssp",
        description=__doc__.splitlines()[0])
    parser.add_argument("scenario", help="the scenario's .ssd file")
    parser.add_argument("--output", default=None,
                        help="the archive to write (default: SCENARIO's name with .ssp, in "
                             "the current folder)")
    parser.add_argument("--for", dest="host", choices=HOSTS, default="any",
                        help="the host it is for: any (default; ecos and this master read "
                             "the components' step sizes) or omsimulator (which refuses "
                             "annotated components: the step sizes are kept in this master's run "
                             "settings)")
    parser.set_defaults(func=run)
