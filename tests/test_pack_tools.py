"""`cosim pack` for other SSP tools (issue 16's remaining items): every Component says its
type (application/x-fmu-sharedlibrary) and the System carries the base step in the
annotation OMSimulator reads, as OMSimulator's importer (pugixml, names with their
prefixes) looks for it: the first ssc:Annotation of the System's ssd:Annotations, of type
org.openmodelica, holding oms:Annotations/oms:SimulationInformation/oms:FixedStepMaster
with a stepSize. Our own reader still reads the pack as the scenario.

`--for omsimulator`: OMSimulator v3.0.0 refuses a Component that has annotations ("Wrong
xml schema detected. Unexpected tag ssd:Annotations"), and the mission's carry their
osp:StepSizeHint; that pack keeps the hints in this master's run settings instead. With
COSIM_OMSIMULATOR set to an OMSimulator binary (built from its sources: docs/fmu-hosting.md),
each pack is also loaded and run in it."""

from __future__ import annotations

import os
import subprocess
import sys
import zipfile

import pytest
from conftest import ORCHESTRATION, ROOT
from lxml import etree

from cosim.ssp import NS, read_ssd

FMU_TYPE = "application/x-fmu-sharedlibrary"
OMS = "https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd"


def packed(scenario: str, tmp_path, *options: str) -> tuple[etree._Element, bytes, object]:
    archive = tmp_path / f"{scenario}.ssp"
    run = subprocess.run([sys.executable, "-m", "cosim.cli", "pack",
                          str(ORCHESTRATION / f"{scenario}.ssd"), "--output", str(archive),
                          *options], capture_output=True, text=True, timeout=120)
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


def test_a_pack_for_omsimulator_keeps_the_steps_out_of_the_components(tmp_path):
    root, _, scenario = packed("mission", tmp_path, "--for", "omsimulator")
    assert root.findall(".//ssd:Component/ssd:Annotations", NS) == []
    original = read_ssd(ORCHESTRATION / "mission.ssd")
    steps = {name: c.step for name, c in scenario.components.items()}
    assert steps == {name: c.step for name, c in original.components.items()}
    assert len(set(steps.values())) == 2  # still multi-rate for this master
    first = root.find("ssd:System/ssd:Annotations/ssc:Annotation", NS)
    assert first.get("type") == "org.openmodelica"


def test_a_component_annotation_omsimulator_refuses_and_pack_cannot_move_is_one_line(
        tmp_path):
    text = (ORCHESTRATION / "pointing.ssd").read_text()
    end = text.index("</ssd:ParameterBindings>") + len("</ssd:ParameterBindings>")
    text = text[:end] + ('<ssd:Annotations><ssc:Annotation type="com.example.layout">'
                         '<x/></ssc:Annotation></ssd:Annotations>') + text[end:]
    ssd = tmp_path / "annotated.ssd"
    ssd.write_text(text.replace('source="pointing/', f'source="{ORCHESTRATION}/pointing/')
                   .replace('source="../build', f'source="{ROOT}/build'))
    run = subprocess.run([sys.executable, "-m", "cosim.cli", "pack", str(ssd), "--output",
                          str(tmp_path / "a.ssp"), "--for", "omsimulator"],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 2, (run.stdout, run.stderr)
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and "com.example.layout" in lines[0], run.stderr


@pytest.mark.skipif(not os.environ.get("COSIM_OMSIMULATOR"),
                    reason="COSIM_OMSIMULATOR names no OMSimulator binary (none is built here "
                           "by the suite: it builds from source in about 20 minutes)")
@pytest.mark.parametrize(("scenario", "options"), [("pointing", ()), ("deployment", ()),
                                                   ("mission", ("--for", "omsimulator"))])
def test_each_pack_loads_and_runs_in_omsimulator(scenario, options, tmp_path):
    packed(scenario, tmp_path, *options)
    run = subprocess.run([os.environ["COSIM_OMSIMULATOR"], f"{scenario}.ssp",
                          "--stopTime=1", f"--resultFile={scenario}.csv"], cwd=tmp_path,
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    said = run.stdout + run.stderr
    assert "error" not in said and "warning" not in said, said[-2000:]
    assert (tmp_path / f"{scenario}.csv").stat().st_size > 0
