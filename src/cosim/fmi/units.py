"""SI units as FMI 2.0 UnitDefinitions: base-unit exponents, and display units for people."""

from __future__ import annotations

from xml.etree.ElementTree import Element, SubElement

# name: (exponents of kg, m, s, rad), display units (name, factor from SI)
UNITS: dict[str, tuple[dict[str, int], list[tuple[str, float]]]] = {
    "s": ({"s": 1}, []),
    "m": ({"m": 1}, [("km", 1e-3)]),
    "m2": ({"m": 2}, []),
    "m/s": ({"m": 1, "s": -1}, []),
    "kg": ({"kg": 1}, []),
    "kg.m2": ({"kg": 1, "m": 2}, []),
    "N": ({"kg": 1, "m": 1, "s": -2}, []),
    "N.m": ({"kg": 1, "m": 2, "s": -2}, []),
    "N/m": ({"kg": 1, "s": -2}, []),
    "N.s/m": ({"kg": 1, "s": -1}, []),
    "N.m/rad": ({"kg": 1, "m": 2, "s": -2, "rad": -1}, []),
    "N.m.s/rad": ({"kg": 1, "m": 2, "s": -1, "rad": -1}, []),
    "rad": ({"rad": 1}, [("deg", 57.29577951308232)]),
    "rad/s": ({"rad": 1, "s": -1}, [("deg/s", 57.29577951308232)]),
    "rad/s2": ({"rad": 1, "s": -2}, [("deg/s2", 57.29577951308232)]),
    "rad/m": ({"rad": 1, "m": -1}, []),
    "1/s": ({"s": -1}, []),
    "1/s2": ({"s": -2}, []),
    "Hz": ({"s": -1}, []),
}

DISPLAY = {"rad": "deg", "rad/s": "deg/s", "rad/s2": "deg/s2"}


def unit_definitions(used: set[str]) -> Element:
    root = Element("UnitDefinitions")
    for name in sorted(used):
        exponents, displays = UNITS[name]
        unit = SubElement(root, "Unit", name=name)
        SubElement(unit, "BaseUnit", {k: str(v) for k, v in exponents.items()})
        for display, factor in displays:
            SubElement(unit, "DisplayUnit", name=display, factor=repr(factor))
    return root
