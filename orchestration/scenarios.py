"""Writes the project's SSP scenarios (the .ssd and .ssv files beside this script).

    python orchestration/scenarios.py [OUT_DIR]   (default: beside this script)

The files it writes are the scenarios' source as committed; a test checks that they are
what this script writes. Parameters come from the cores' documented defaults.
"""

from __future__ import annotations

import math
import sys
import xml.etree.ElementTree as ET
from dataclasses import asdict
from pathlib import Path

SOURCE = Path(__file__).resolve().parent
sys.path.insert(0, str(SOURCE.parent / "src"))
HERE = Path(sys.argv[1]).resolve() if __name__ == "__main__" and len(sys.argv) > 1 else SOURCE

from cosim.adcs.attitude_control import AcsParameters  # noqa: E402
from cosim.adcs.drives import SUBREFLECTOR  # noqa: E402
from cosim.scenarios import pointing  # noqa: E402
from cosim.ssp import NS  # noqa: E402

FMU = "../build/fmus/{}.fmu"
FMU_DIR = SOURCE.parent / "build" / "fmus"
INTEGER_PARAMETERS = {"seed", "n_segments", "mode"}
for prefix, uri in NS.items():
    ET.register_namespace(prefix, uri)


def q(prefix: str, tag: str) -> str:
    return f"{{{NS[prefix]}}}{tag}"


def parameter_set(name: str, values: dict) -> ET.Element:
    root = ET.Element(q("ssv", "ParameterSet"), version="1.0", name=name)
    params = ET.SubElement(root, q("ssv", "Parameters"))
    for key, value in values.items():
        node = ET.SubElement(params, q("ssv", "Parameter"), name=key)
        kind = "Integer" if key in INTEGER_PARAMETERS else "Real"
        ET.SubElement(node, q("ssv", kind), value=str(int(value) if kind == "Integer"
                                                      else repr(float(value))))
    return root


def write(element: ET.Element, path: Path) -> None:
    ET.indent(element)
    path.parent.mkdir(parents=True, exist_ok=True)
    ET.ElementTree(element).write(path, encoding="UTF-8", xml_declaration=True)


def scenario(name: str, description: str, components: dict, connections: list,
             stop_time: float, base_step: float, outputs: list[str],
             output_interval: float | None, algorithm: str = "jacobi",
             extrapolation: str = "zoh", run_settings: dict[str, str] | None = None) -> None:
    """components: name -> (fmu, parameters, step hint or None). output_interval None: a
    row at every communication point. run_settings: more cosim:Run attributes (the step
    control's, docs/master.md)."""
    from fmpy import read_model_description

    root = ET.Element(q("ssd", "SystemStructureDescription"), name=name, version="1.0")
    system = ET.SubElement(root, q("ssd", "System"), name=name, description=description)
    elements = ET.SubElement(system, q("ssd", "Elements"))
    for comp, (fmu, params, step) in components.items():
        node = ET.SubElement(elements, q("ssd", "Component"), name=comp,
                             source=FMU.format(fmu))
        # the connected ports, as libcosim needs them declared (types from the FMU)
        used = [(b, "input") for a, o, c, b in connections if c == comp]
        used += [(o, "output") for a, o, c, b in connections if a == comp]
        if used:
            types = {v.name: v.type for v in
                     read_model_description(str(FMU_DIR / f"{fmu}.fmu")).modelVariables}
            ports = ET.SubElement(node, q("ssd", "Connectors"))
            for port, kind in dict.fromkeys(used):
                connector = ET.SubElement(ports, q("ssd", "Connector"), name=port, kind=kind)
                ET.SubElement(connector, q("ssc", types[port]))
        if params:
            ssv = f"{name}/{comp}.ssv"
            write(parameter_set(f"{name}.{comp}", params), HERE / ssv)
            bindings = ET.SubElement(node, q("ssd", "ParameterBindings"))
            ET.SubElement(bindings, q("ssd", "ParameterBinding"), source=ssv)
        if step is not None:
            notes = ET.SubElement(node, q("ssd", "Annotations"))
            note = ET.SubElement(notes, q("ssc", "Annotation"), type="com.opensimulationplatform")
            ET.SubElement(note, q("osp", "StepSizeHint"), value=repr(step))
    # the schema wants at least one Connection in a Connections element
    links = ET.SubElement(system, q("ssd", "Connections")) if connections else None
    for a, out, b, inp in connections:
        ET.SubElement(links, q("ssd", "Connection"), startElement=a, startConnector=out,
                      endElement=b, endConnector=inp)
    experiment = ET.SubElement(root, q("ssd", "DefaultExperiment"), startTime="0.0",
                               stopTime=repr(stop_time))
    notes = ET.SubElement(experiment, q("ssd", "Annotations"))
    osp = ET.SubElement(notes, q("ssc", "Annotation"), type="com.opensimulationplatform")
    algo = ET.SubElement(osp, q("osp", "Algorithm"))
    ET.SubElement(algo, q("osp", "FixedStepAlgorithm"), baseStepSize=repr(base_step))
    run_note = ET.SubElement(notes, q("ssc", "Annotation"), type="org.cosim.run")
    interval = {} if output_interval is None else {"outputInterval": repr(output_interval)}
    run = ET.SubElement(run_note, q("cosim", "Run"), algorithm=algorithm,
                        extrapolation=extrapolation, **interval, **(run_settings or {}))
    for variable in outputs:
        ET.SubElement(run, q("cosim", "Output"), variable=variable)
    write(root, HERE / f"{name}.ssd")


def loop_components(prefix: str, step: float | None, seed: int = 1) -> tuple[dict, list]:
    """One pointing loop's components; `seed` is its sensor's noise seed (two loops with
    one seed would see the very same noise)."""
    params = pointing.loop_parameters(SUBREFLECTOR)
    params["sensor"] = params["sensor"] | {"seed": seed}
    components = {f"{prefix}{name}": (fmu, params[name], step)
                  for name, fmu in pointing.FMUS.items()}
    connections = [(f"{prefix}{c.source}", c.output, f"{prefix}{c.target}", c.input)
                   for c in pointing.CONNECTIONS]
    return components, connections


def main() -> None:
    scenario("deployment", "The note's deployment: alpha = 0.7, the tether FMU alone",
             {"tether": ("TetherSpacecraft", {"alpha": 0.7}, None)}, [], 21600.0, 0.5,
             ["tether.tension", "tether.in_plane_angle", "tether.length",
              "tether.n_particles", "tether.slack", "tether.att_pitch"], 0.5)

    loop, links = loop_components("", None)
    scenario("pointing", "One subreflector pointing loop under a 0.001 deg/s attitude ramp",
             {"ramp": ("AttitudeRamp", {"rate": math.radians(0.001)}, None)} | loop,
             [("ramp", "attitude", "sensor", "attitude"),
              ("ramp", "attitude_acceleration", "boom", "attitude_acceleration"), *links],
             30.0, SUBREFLECTOR.sample_period,
             ["sensor.pointing_error", "sensor.measured_error", "ape.drive_command",
              "apm.drive_torque", "boom.tip_rotation"], SUBREFLECTOR.sample_period)

    ts = SUBREFLECTOR.sample_period
    roll, roll_links = loop_components("roll_", ts, seed=2)
    pitch, pitch_links = loop_components("pitch_", ts, seed=1)
    acs = asdict(AcsParameters())
    attitude = ["att_roll", "att_pitch", "att_yaw", "rate_roll", "rate_pitch", "rate_yaw"]
    scenario(
        "mission", "Tether deployment at alpha = 0.7 under attitude control, with roll and "
        "pitch subreflector pointing loops fed by the spacecraft's attitude",
        {"tether": ("TetherSpacecraft", {"alpha": 0.7}, 0.1), "acs": ("AttitudeControl", acs,
                                                                      0.1)} | roll | pitch,
        [*(("tether", a, "acs", a) for a in attitude),
         *(("acs", f"torque_{i}", "tether", f"torque_{i}") for i in (1, 2, 3)),
         ("tether", "att_roll", "roll_sensor", "attitude"),
         ("tether", "att_pitch", "pitch_sensor", "attitude"), *roll_links, *pitch_links],
        21600.0, ts,
        ["tether.tension", "tether.length", "tether.n_particles", "tether.in_plane_angle",
         *(f"tether.{a}" for a in attitude), "acs.torque_1", "acs.torque_2", "acs.torque_3",
         "roll_sensor.pointing_error", "pitch_sensor.pointing_error"], 0.2,
        extrapolation="linear",  # the 0.1 s attitude into 0.02 s loops: docs/scenarios.md
        # inert at fixed steps (the default); `cosim run --step-control indicator` then
        # runs the setting docs/master.md measures: the loops at their period, trailing,
        # reading the attitude along the parabola
        run_settings={"rtol": "0.1", "atol": "1e-9", "errorScale": "range",
                      "sampled": " ".join([*roll, *pitch]),
                      "trailingInterpolation": "quadratic"})


if __name__ == "__main__":
    main()
