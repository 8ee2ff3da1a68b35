"""`cosim pack` for other SSP tools (issue 16's remaining items): every Component says its
type (application/x-fmu-sharedlibrary) and the System carries the base step in the
annotation OMSimulator reads, as OMSimulator's importer (pugixml, names with their
prefixes) looks for it: the first ssc:Annotation of the System's ssd:Annotations, of type
org.openmodelica, holding oms:Annotations/oms:SimulationInformation/oms:FixedStepMaster
with a stepSize. Our own reader still reads the pack as the scenario."""

from __future__ import annotations

import subprocess
import sys
import zipfile

import pytest
from conftest import ROOT
from lxml import etree

from cosim.ssp import NS, read_ssd

ORCHESTRATION = ROOT / "orchestration"
FMU_TYPE = "application/x-fmu-sharedlibrary"
OMS = "https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd"


def packed(scenario: str, tmp_path) -> tuple[etree._Element, bytes, object]:
    archive = tmp_path / f"{scenario}.ssp"
    run = subprocess.run([sys.executable, "-m", "cosim.cli", "pack",
                          str(ORCHESTRATION / f"{scenario}.ssd"), "--output", str(archive)],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    unpacked = tmp_path / "unpacked"
    with zipfile.ZipFile(archive) as files:
        files.extractall(unpacked)
        text = files.read("SystemStructure.ssd")
    return etree.fromstring(text), text, read_ssd(unpacked / "SystemStructure.ssd")


@pytest.mark.parametrize("scenario", ["pointing", "mission", "deployment"])
def test_components_say_their_type(scenario, tmp_path):
    root, _, _ = packed(scenario, tmp_path)
    components = root.findall(".//ssd:Component", NS)
    assert components and all(c.get("type") == FMU_TYPE for c in components)


@pytest.mark.parametrize("scenario", ["pointing", "mission", "deployment"])
def test_the_base_step_is_in_omsimulator_s_annotation(scenario, tmp_path):
    root, text, reread = packed(scenario, tmp_path)
    original = read_ssd(ORCHESTRATION / f"{scenario}.ssd")
    # OMSimulator reads names with their prefixes (pugixml): the prefixes must be these
    assert b'xmlns:oms="' + OMS.encode() + b'"' in text
    for prefixed in (b"<ssc:Annotation type=\"org.openmodelica\">", b"<oms:Annotations>",
                     b"<oms:SimulationInformation>", b"<oms:FixedStepMaster "):
        assert prefixed in text, prefixed
    system = root.find("ssd:System", NS)
    annotations = system[-1]  # after Elements and Connections, as the schema orders them
    assert annotations.tag == f"{{{NS['ssd']}}}Annotations"
    first = annotations.find("ssc:Annotation", NS)  # OMSimulator looks at the first only
    assert first.get("type") == "org.openmodelica"
    master = first.find(f"{{{OMS}}}Annotations/{{{OMS}}}SimulationInformation/"
                        f"{{{OMS}}}FixedStepMaster")
    assert master.get("description") == "oms-ma"  # OMSimulator's fixed-step master
    assert float(master.get("stepSize")) == original.base_step
    # and our reader reads the pack as the scenario
    assert (reread.start_time, reread.stop_time, reread.base_step, reread.outputs) == (
        original.start_time, original.stop_time, original.base_step, original.outputs)
    assert reread.connections == original.connections
    for name, component in original.components.items():
        assert reread.components[name].parameters == component.parameters
        assert reread.components[name].step == component.step
