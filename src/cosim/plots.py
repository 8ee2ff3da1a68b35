"""Pictures of results, their axes labelled in units.

A result's columns come with their units (`units`: column -> {"unit", and where the FMU
names one "display_unit", "factor", "offset"}, as cosim.scenarios.runner.column_units
gives them and a result CSV's metadata keeps them). A column is drawn in its display unit
where it declares one (degrees for angles), else in its unit; where the largest value
would be below 0.1 the unit takes an SI prefix (mdeg, µrad, nm) so the tick labels are
numbers a reader can take in. Dimensionless columns say [-]; a column whose unit is not
known (a CSV written before units were recorded) is labelled without one.
"""

from __future__ import annotations

import re
import textwrap
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from cosim.results import atomic_path


def deployment_figure(columns: dict[str, np.ndarray], path: Path, title: str) -> Path:
    """The note's Fig. 2: exit tension, in-plane angle and deployed length against time."""
    t = columns["time"] / 3600.0
    fig, axes = plt.subplots(3, 1, figsize=(8, 9), sharex=True)
    axes[0].plot(t, columns["tension"], lw=0.3, color="k")
    axes[0].set_ylabel("tether tension at exit [N]")
    axes[0].axhline(0.0, color="r", lw=0.6, ls=":")
    axes[1].plot(t, np.degrees(columns["in_plane_angle"]), color="C0")
    axes[1].set_ylabel("in-plane angle [deg]\n(positive leading)")
    axes[2].plot(t, columns["length"], color="C2")
    axes[2].set_ylabel("deployed length [m]")
    axes[2].set_xlabel("time [h]")
    if "n_particles" in columns:
        n = columns["n_particles"]
        for i in np.nonzero(np.diff(n) > 0)[0]:
            for ax in axes:
                ax.axvline(t[i + 1], color="0.6", lw=0.6, ls="--")
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, path)


def eq1_figure(points: list[dict], path: Path) -> Path:
    """The fragment's Fig. 2: pointing error against control frequency for three attitude
    rates; lines Eq. (1), markers the simulated loop."""
    fig, ax = plt.subplots(figsize=(7, 5))
    f = np.logspace(np.log10(0.04), np.log10(2.5), 100)
    for i, rate in enumerate(sorted({p["rate_deg"] for p in points})):
        ax.loglog(f, rate / (2 * np.pi * f), color=f"C{i}", label=f"Eq. (1), {rate:g} deg/s")
        sim = [p for p in points if p["rate_deg"] == rate]
        ax.loglog([p["f_a"] for p in sim], [p["simulated_deg"] for p in sim], "o",
                  color=f"C{i}", mfc="none", ms=8, label=f"simulated loop, {rate:g} deg/s")
    ax.axhline(0.001, color="k", ls=":", lw=0.8)
    ax.text(0.045, 0.00105, "0.001 deg target", fontsize=8)
    ax.set_xlabel("antenna drive control frequency f_a [Hz]")
    ax.set_ylabel("pointing control error [deg]")
    ax.set_title("Pointing error for an attitude ramp (the fragment's Fig. 2)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return _save(fig, path)


def sweep_figure(sweeps: dict[str, list], limits: dict[str, float], path: Path) -> Path:
    """The 1/10 rule: peak pointing error under a ramp, and the linear analysis's spectral
    radius, against f_a / f_n for each drive."""
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(7, 7), sharex=True)
    for i, (name, points) in enumerate(sweeps.items()):
        ratios = [p.ratio for p in points]
        top.semilogy(ratios, [p.peak_deg for p in points], "o-", color=f"C{i}", label=name)
        bottom.plot(ratios, [p.spectral_radius for p in points], "s-", color=f"C{i}",
                    label=f"{name} (linear analysis)")
        for ax in (top, bottom):
            ax.axvline(limits[name], color=f"C{i}", ls="--", lw=0.8)
    top.axhline(0.001, color="k", ls=":", lw=0.8)
    top.set_ylabel("peak pointing error under a\n0.001 deg/s ramp [deg]")
    bottom.axhline(1.0, color="k", lw=0.8)
    bottom.set_ylabel("closed-loop spectral radius [-]\n(> 1: unstable)")
    bottom.set_xlabel("control frequency / boom eigenfrequency, f_a / f_n [-]")
    for ax in (top, bottom):
        ax.axvline(0.1, color="0.5", ls=":", lw=1.0)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    top.set_title("The 1/10 rule: where each drive loses stability (dashed)")
    fig.tight_layout()
    return _save(fig, path)


def _save(fig, path: Path) -> Path:
    """Write the figure atomically (an interrupted save leaves no truncated PNG)."""
    path = Path(path)
    try:
        with atomic_path(path) as temporary:
            fig.savefig(temporary, dpi=120, format=path.suffix.lstrip(".") or "png")
    finally:
        plt.close(fig)
    return path


AXIS_PREFIXES = ("roll_", "pitch_", "yaw_")
AXIS_SUFFIX = re.compile(r"_(?:[0-9]+|[xyz]|roll|pitch|yaw)$")


def panel_key(column: str) -> str:
    """The panel a column belongs to: its name with the axis or index it carries replaced
    by '*' (`tether.att_roll` and `tether.att_pitch` share `tether.att_*`,
    `roll_sensor.pointing_error` and `pitch_sensor.pointing_error` share
    `*_sensor.pointing_error`)."""
    instance, dot, variable = column.rpartition(".")
    for prefix in AXIS_PREFIXES:
        if instance.startswith(prefix) and len(instance) > len(prefix):
            instance = "*_" + instance[len(prefix):]
            break
    variable = AXIS_SUFFIX.sub("_*", variable)
    return f"{instance}{dot}{variable}"


def panels(columns: dict[str, np.ndarray]) -> tuple[dict[str, list[str]], list[str]]:
    """The varying columns grouped into panels (by `panel_key`, in the order of first
    appearance), and the columns that are constant, which are named, not drawn."""
    groups: dict[str, list[str]] = {}
    constant = []
    for name in columns:
        if name == "time":
            continue
        values = np.asarray(columns[name], float)
        finite = values[np.isfinite(values)]
        if len(values) and len(finite) == len(values) and np.all(finite == finite[0]):
            constant.append(name)
        else:
            groups.setdefault(panel_key(name), []).append(name)
    # a panel left with one varying column is named by it (the others were constant)
    return {names[0] if len(names) == 1 else key: names for key, names in groups.items()
            }, constant


PREFIXES = {-3: "m", -6: "µ", -9: "n"}
Units = dict[str, dict]


def in_unit(arrays: list[np.ndarray], unit: dict | None) -> tuple[list[np.ndarray], str]:
    """Arrays of one quantity, as one axis draws them: non-finite values left out, in
    the display unit `unit` declares (else its unit), scaled by one SI prefix where the
    largest is below 0.1, or by a power of ten where it would overflow the axis
    arithmetic (near 1e308). Returns them and the label's unit text (' [mdeg]'; '' for
    an unknown unit)."""
    arrays = [np.where(np.isfinite(a), a, np.nan)
              for a in (np.asarray(a, float) for a in arrays)]
    peak = max((np.nanmax(np.abs(a)) for a in arrays if np.any(np.isfinite(a))), default=0.0)
    if peak > 1e150:  # before the display factor, which would overflow it to inf
        exponent = int(np.floor(np.log10(peak)))
        arrays = [a / 10.0**exponent for a in arrays]
        peak /= 10.0**exponent
        note = f" [x 1e{exponent}]"
    else:
        note = ""
    if unit is None:
        return arrays, note
    name = unit.get("unit") or ""
    if unit.get("display_unit"):
        factor, offset = unit.get("factor", 1.0), 0.0 if note else unit.get("offset", 0.0)
        arrays = [factor * a + offset for a in arrays]
        peak = abs(factor) * peak + abs(offset)
        name = unit["display_unit"]
    if name and not name[0].isdigit() and 0 < peak < 0.1 and not note and \
            not unit.get("offset"):
        exponent = max(-9, 3 * int(np.floor((np.log10(peak) + 1) / 3)))
        arrays = [a / 10.0**exponent for a in arrays]
        name = PREFIXES[exponent] + name
    return arrays, f" [{name or '-'}]{note}"


def time_histories(columns: dict[str, np.ndarray], path: Path, title: str,
                   units: Units | None = None) -> Path:
    """Every recorded variable against time: related columns (axes, indices) share a
    panel and its unit; constant columns are listed with their value instead of drawn as
    flat lines. Non-finite values are left out."""
    groups, constant = panels(columns)
    t = columns["time"]
    count = max(len(groups), 1)
    fig, axes = plt.subplots(count, 1, figsize=(8, 1.8 * count + 1.4), sharex=True,
                             squeeze=False)
    for ax, (key, names) in zip(axes[:, 0], groups.items(), strict=False):
        drawn, unit = in_unit([columns[n] for n in names], _unit(units, names[0]))
        for name, values in zip(names, drawn, strict=True):
            ax.plot(t, values, lw=0.6, label=name if len(names) > 1 else None)
        ax.set_ylabel(key + unit, fontsize=7, rotation=0, ha="right")
        if len(names) > 1:
            ax.legend(fontsize=6, loc="best")
        ax.grid(alpha=0.3)
    if not groups:
        axes[0, 0].set_axis_off()
    axes[-1, 0].set_xlabel("time [s]")
    fig.suptitle(title)
    if constant:
        listed = ", ".join(f"{n} = {columns[n][0] + 0.0:g}{_unit_text(units, n)}"
                           for n in constant)  # + 0.0: no -0
        fig.text(0.01, 0.005, textwrap.fill(f"constant, not drawn: {listed}", 130),
                 fontsize=6, va="bottom")
    fig.tight_layout(rect=(0, 0.02 + 0.012 * (len(constant) // 6) if constant else 0, 1, 1))
    return _save(fig, path)


def _unit(units: Units | None, column: str) -> dict | None:
    return None if units is None else units.get(column)


def _unit_text(units: Units | None, column: str) -> str:
    """' unit' for a constant's value, in SI (the CSV's)."""
    unit = (_unit(units, column) or {}).get("unit")
    return f" {unit}" if unit else ""


# what a pointing figure assumes of a result without recorded units (older CSVs)
POINTING_UNITS = {"pointing_error": {"unit": "rad", "display_unit": "deg",
                                     "factor": float(np.degrees(1.0)), "offset": 0.0},
                  "tension": {"unit": "N"}}


def _pointing_unit(units: Units | None, column: str) -> dict:
    return _unit(units, column) or POINTING_UNITS[column.rpartition(".")[2]]


def insertion_times(columns: dict[str, np.ndarray]) -> np.ndarray:
    for key in columns:
        if key.endswith("n_particles"):
            n = columns[key]
            return columns["time"][1:][np.diff(n) > 0]
    return np.array([])


def pointing_figures(columns: dict[str, np.ndarray], out: Path, name: str,
                     units: Units | None = None) -> list[Path]:
    """Pointing error per axis over the whole run, insertions marked, and a zoom around
    the first insertion. The axes' errors share one scale and unit."""
    errors = [k for k in columns if k.endswith("pointing_error")]
    if not errors:
        return []
    t = columns["time"]
    inserts = insertion_times(columns)
    tension = next((k for k in columns if k.endswith("tension")), None)
    hours = len(t) > 1 and t[-1] - t[0] > 7200.0  # a short run in s, not 0.001 h
    scale, time_unit = (3600.0, "h") if hours else (1.0, "s")
    paths = [_pointing_figure(columns, errors, tension, units, t / scale, slice(None),
                              [ti / scale for ti in inserts],
                              f"{name}: pointing error over the deployment (red: particle "
                              "insertions)", f"time [{time_unit}]",
                              out / f"{name}_pointing_error.png")]
    if len(inserts):
        t0 = inserts[0]
        window = (t > t0 - 20) & (t < t0 + 60)
        paths.append(_pointing_figure(
            columns, errors, tension, units, t[window] - t0, window, [0.0],
            f"{name}: around the first insertion (t = {t0:.1f} s)",
            "time from the insertion [s]", out / f"{name}_first_insertion.png"))
    return paths


def _pointing_figure(columns, errors: list[str], tension: str | None, units: Units | None,
                     t: np.ndarray, rows, marks: list[float], title: str, xlabel: str,
                     path: Path) -> Path:
    """One panel per pointing error (sharing a y axis and its unit), and the tension."""
    count = len(errors) + (tension is not None)
    fig, axes = plt.subplots(count, 1, figsize=(9, 2.4 * count), sharex=True, squeeze=False)
    axes = axes[:, 0]
    drawn, unit = in_unit([np.asarray(columns[k])[rows] for k in errors],
                          _pointing_unit(units, errors[0]))
    for ax, key, values in zip(axes, errors, drawn, strict=False):
        ax.plot(t, values, lw=0.4 if isinstance(rows, slice) else 0.8)
        ax.set_ylabel(f"{key.split('.')[0]}\npointing error{unit}")
        if ax is not axes[0]:
            ax.sharey(axes[0])
    if tension:
        (values,), unit = in_unit([np.asarray(columns[tension])[rows]],
                                  _pointing_unit(units, tension))
        axes[-1].plot(t, values, lw=0.3 if isinstance(rows, slice) else 0.8, color="k")
        axes[-1].set_ylabel(f"tether tension{unit}")
    for ax in axes:
        for mark in marks:
            ax.axvline(mark, color="r", lw=0.7, ls="--")
        ax.grid(alpha=0.3)
    axes[0].set_title(title)
    axes[-1].set_xlabel(xlabel)
    fig.tight_layout()
    return _save(fig, path)
