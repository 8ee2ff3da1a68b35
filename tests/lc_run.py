"""Runs an .ssd in libcosim and prints the recorded values as JSON (run in a fresh process:
the FMUs must find their own `cosim`, and the process must exit cleanly).

    python lc_run.py SCENARIO.ssd STEPS COMPONENT.VARIABLE ... [--set COMPONENT.PARAM=VALUE]
"""

import gc
import json
import sys
from xml.etree import ElementTree as ET

from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
from libcosimpy.CosimObserver import CosimObserver


def main() -> None:
    log_output_level(CosimLogLevel.ERROR)
    args = [a for a in sys.argv[1:] if not a.startswith("--set=")]
    sets = [a[len("--set="):] for a in sys.argv[1:] if a.startswith("--set=")]
    path, steps, variables = args[0], int(args[1]), args[2:]

    root = ET.parse(path).getroot()
    ns = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
          "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
          "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations"}
    base = float(root.find(".//osp:FixedStepAlgorithm", ns).get("baseStepSize"))
    execution = CosimExecution.from_ssp_file(ssp_path=path, step_size=round(base * 1e9))
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)

    def reference(component: str, variable: str) -> tuple[int, int]:
        index = execution.slave_index_from_instance_name(component)
        for v in execution.slave_variables(index):
            name = v.name.decode() if isinstance(v.name, bytes) else v.name
            if name == variable:
                return index, v.reference
        raise KeyError(f"{component}.{variable}")

    for item in sets:
        name, value = item.split("=")
        execution.real_initial_value(*reference(*name.split(".")), float(value))
    refs = [reference(*v.split(".")) for v in variables]
    rows = []
    for _ in range(steps):
        execution.step(1)
        rows.append([observer.last_real_values(i, [r])[0] for i, r in refs])
    print(json.dumps(rows))
    observer = execution = None  # free libcosim before the interpreter exits
    gc.collect()


main()
