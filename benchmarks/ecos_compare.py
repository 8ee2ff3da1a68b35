"""ecos against this master on the pointing loop, each against the converged answer.

The scenario is orchestration/pointing.ssd (one subreflector loop, 30 s, T_s = 0.02 s),
packed by `cosim pack` for ecos (PyPI's ecospy), run as it stands ("noisy") and with the
sensor's noise off ("noise-free"). The sensor draws one noise sample per step, so with
noise the answer changes with the step by the noise itself and never converges: the
convergence study is noise-free. The APE samples at T_s whatever the step (its samples
are the same for any step that divides T_s), so halving the step refines only the
coupling of the continuous FMUs (sensor lag, APM, boom).

- (a) ecos at 0.02 s (its command in docs/fmus.md and in tests/test_any_host.py), driven
  through ecospy's API so the values are read as doubles (its CSV writes 6 decimals:
  1e-6 against a pointing error of 3e-6 rad and a torque of 1e-4 N m); the CSV of
  `ecos simulate` at 0.02 s is checked to equal the API's run to those 6 decimals.
- (b) this master (`cosim run`'s runner, the scenario's Jacobi, zoh) at 0.02 s.
- (c) the converged answer: this master at 0.02 / 2^j, halved until halving changes the
  APM torque by less than TOLERANCE of its peak; the sequence of changes and the order
  they give are printed. The finest run is the reference; its own error is about the last
  change (first order: the changes halve, and their sum from there on is the last one),
  and the Richardson estimate 2 T(h/2) - T(h) is given beside it.
- ecos at the same halved steps, each against (c): does it converge to the same answer,
  and at what order.
- The claimed reason, checked: ecos's algorithm replayed on the same FMUs in FMPy
  (tests/host_checks.ecos_algorithm) with one exchange after each step (ecos) and with
  three (the depth of the chain APE -> APM torque -> boom tip acceleration -> APM),
  each against ecos and against this master; and with two (the boom gets the fresh
  torque, the APM a tip acceleration made from the torque before it), at 0.02 and
  0.005 s, against (c): what each stale link does.
- The noisy scenario halved three times: how far its answer moves with the step.

Comparisons are at common communication points, never interpolated: every run here has
a point at each multiple of 0.02 s, and the points of two runs are matched by their step
counts (k * h), not by the times they printed (ecos adds its step up, and drifts).
Differences are relative to the reference's peak |value| over the run.

Prints Markdown tables, writes benchmarks/results/ecos_compare.json and the figure
benchmarks/results/ecos_compare.png (and docs/ecos-vs-master.png with --docs).

    python benchmarks/ecos_compare.py [--tolerance 1e-3] [--max-halvings 9] [--docs]
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.util
import itertools
import json
import math
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from cosim.scenarios import runner
from cosim.ssp import read_ssd

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
import host_checks as hc  # noqa: E402  (the ecos replica and ecos's own helpers)

STEP = 0.02  # ecos's step in docs/fmus.md and the tests; the scenario's, and T_s
TOLERANCE = 1e-3  # of the torque's peak: a halving that changes less is "converged"
CHAIN_DEPTH = 3  # exchanges that resolve APE -> APM torque -> boom tip accel -> APM
TORQUE, ERROR = "apm.drive_torque", "sensor.pointing_error"
VARIABLES = (TORQUE, ERROR)

@dataclasses.dataclass
class Run:
    """A run's values at its communication points 0, h, 2h, ... (row k is t = k h)."""
    label: str
    step: float
    values: dict[str, np.ndarray]
    wall: float
    time_drift: float = 0.0  # largest |printed time - k h| (ecos sums its steps)

    def at(self, step: float, name: str) -> np.ndarray:
        """The values at the multiples of `step` (a whole multiple of this run's)."""
        every = round(step / self.step)
        assert abs(every * self.step - step) < 1e-12 * step, (step, self.step)
        return self.values[name][::every]


def steps_of(stop: float, step: float) -> int:
    steps = round(stop / step)
    assert abs(steps * step - stop) < 1e-9, (stop, step)
    return steps


def ecos_run(ssp: Path, step: float, stop: float) -> Run:
    names = [n.replace(".", "::") for n in VARIABLES]
    start = time.perf_counter()
    rows = hc.ecos_values(ssp, step, steps_of(stop, step), names)
    wall = time.perf_counter() - start
    drift = float(np.max(np.abs(rows[:, 0] - step * np.arange(len(rows)))))
    return Run(f"ecos {step:g} s", step,
               {n: rows[:, 1 + k] for k, n in enumerate(VARIABLES)}, wall, drift)


def ecos_cli_matches(ssp: Path, api: Run, stop: float, folder: Path) -> float:
    """`ecos simulate` (docs/fmus.md's command) at the API run's step: the largest
    difference from the API's values, which must be within the 6 decimals it writes."""
    ecos = hc.ecos_binary(folder)
    done = hc.run_ecos(ecos, ssp, api.step, stop, folder, "--parameterSet", "pointing")
    if done.returncode != 0:
        raise RuntimeError(f"ecos simulate: {done.stderr.strip()[-500:]}")
    columns = hc.read_ecos_csv(folder / "pointing.csv")
    worst = 0.0
    for name in VARIABLES:
        printed = columns[name.replace(".", "::")]
        ours = api.values[name][:len(printed)]
        off = np.abs(printed - ours)
        assert np.all(off <= hc.printed_precision(ours)), (name, off.max())
        worst = max(worst, float(off.max()))
    return worst


def master_run(ssd: Path, step: float, stop: float) -> Run:
    scenario = dataclasses.replace(read_ssd(ssd), base_step=step, output_interval=step)
    start = time.perf_counter()
    columns, _ = runner.run(scenario, stop)
    wall = time.perf_counter() - start
    assert len(columns["time"]) == steps_of(stop, step) + 1
    assert np.allclose(columns["time"], step * np.arange(len(columns["time"])), atol=1e-9)
    return Run(f"master {step:g} s", step, {n: columns[n] for n in VARIABLES}, wall)


def replica_run(ssd: Path, step: float, stop: float, levels: int) -> Run:
    names = [n.replace(".", "::") for n in VARIABLES]
    start = time.perf_counter()
    out = hc.ecos_algorithm(ssd, steps_of(stop, step), names, levels=levels, step=step)
    wall = time.perf_counter() - start
    return Run(f"ecos's algorithm, {levels} exchange(s)", step,
               {n: out[n.replace(".", "::")] for n in VARIABLES}, wall)


def against(run: Run, reference: Run, step: float = STEP) -> dict:
    """run - reference at the multiples of `step`: largest and RMS, relative to the
    reference's peak |value|, per variable; and where the largest is."""
    out = {}
    for name in VARIABLES:
        ref = reference.at(step, name)
        off = run.at(step, name) - ref
        peak = float(np.max(np.abs(ref)))
        worst = int(np.argmax(np.abs(off)))
        out[name] = {"max": float(np.abs(off[worst])) / peak,
                     "rms": float(np.sqrt(np.mean(off ** 2))) / peak,
                     "max_abs": float(np.abs(off[worst])), "at_time": worst * step,
                     "reference_peak": peak}
    return out


def halvings(make, tolerance: float, most: int, until_converged: bool) -> tuple[list, list]:
    """make(h) at h = STEP / 2^j; each halving's change of the torque (at h's points,
    relative to the finer run's peak) and the order log2(change_j-1 / change_j)."""
    runs, changes = [make(STEP)], []
    for j in range(1, most + 1):
        runs.append(make(STEP / 2 ** j))
        coarse, fine = runs[-2], runs[-1]
        change = against(coarse, fine, coarse.step)[TORQUE]["max"]
        order = math.log2(changes[-1]["change"] / change) if changes else None
        changes.append({"from": coarse.step, "to": fine.step, "change": change,
                        "order": order})
        print(f"  {coarse.label} -> {fine.step:g} s: the torque changes by {change:.3e} "
              f"of its peak" + (f" (order {order:.2f})" if order else ""), flush=True)
        if until_converged and change < tolerance:
            break
    return runs, changes


def richardson(coarse: Run, fine: Run, order: float = 1.0) -> Run:
    """The extrapolation of two runs of a method of the given order, at coarse's points."""
    factor = 2 ** order - 1
    values = {n: fine.at(coarse.step, n) + (fine.at(coarse.step, n) - coarse.values[n])
              / factor for n in VARIABLES}
    return Run(f"Richardson from {coarse.step:g} and {fine.step:g} s", coarse.step, values,
               0.0)


def figure(ecos: Run, master: Run, converged: Run, path: Path) -> None:
    """The APM torque at the start (the converged run whole, and at the 0.02 s points the
    comparisons use), and each 0.02 s run's difference from it at those points."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (start, off) = plt.subplots(2, 1, figsize=(9, 7))
    window = 1.0
    t = converged.step * np.arange(len(converged.values[TORQUE]))
    keep = t <= window + 1e-9
    start.plot(t[keep], 1e3 * converged.values[TORQUE][keep], color="0.75", lw=0.8,
               label=f"{converged.label} (converged), every step")
    grid = STEP * np.arange(len(converged.at(STEP, TORQUE)))
    points = grid <= window + 1e-9
    reference = converged.at(STEP, TORQUE)
    start.plot(grid[points], 1e3 * reference[points], color="k", lw=2, marker="o", ms=3,
               label="converged, at the 0.02 s points (just after each APE sample)")
    for run, colour in ((master, "tab:blue"), (ecos, "tab:red")):
        values = run.at(STEP, TORQUE)
        start.plot(grid[points], 1e3 * values[points], color=colour, lw=1, marker=".",
                   label=run.label)
        diff = against(run, converged)[TORQUE]
        off.plot(grid, 1e3 * (values - reference), color=colour, lw=0.8,
                 label=f"{run.label}: largest {100 * diff['max']:.1f} %, RMS "
                       f"{100 * diff['rms']:.1f} % of the peak")
    start.set_title("Pointing loop, noise-free sensor: APM drive torque")
    start.set_ylabel("torque (mN m)")
    start.legend(fontsize=8)
    off.set_title("minus the converged torque, at the 0.02 s points", fontsize=10)
    off.set_ylabel("difference (mN m)")
    off.set_xlabel("time (s)")
    off.legend(fontsize=8)
    for axis in (start, off):
        axis.grid(alpha=0.3)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def percent(x: float) -> str:
    return f"{100 * x:.2f} %" if x >= 1e-4 or x == 0 else f"{100 * x:.1e} %"


def row(label: str, diff: dict) -> str:
    t, e = diff[TORQUE], diff[ERROR]
    return (f"| {label} | {percent(t['max'])} (t = {t['at_time']:.2f} s) | "
            f"{percent(t['rms'])} | {percent(e['max'])} | {percent(e['rms'])} |")


HEADER = ("| run | torque: largest | torque: RMS | pointing error: largest | "
          "pointing error: RMS |\n|---|---|---|---|---|")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tolerance", type=float, default=TOLERANCE)
    parser.add_argument("--max-halvings", type=int, default=9)
    parser.add_argument("--stop", type=float, default=30.0)
    parser.add_argument("--docs", action="store_true", help="copy the figure into docs/")
    args = parser.parse_args()
    if importlib.util.find_spec("ecospy") is None:
        sys.exit("ecospy is not installed (pip install ecospy: it is a dev dependency)")
    stop = args.stop
    results: dict = {"step": STEP, "stop_time": stop, "tolerance": args.tolerance,
                     "differences": "relative to the reference's peak |value|, at the "
                                    "multiples of 0.02 s"}
    with tempfile.TemporaryDirectory(prefix="ecos_compare_") as tmp:
        tmp = Path(tmp)
        scenarios = {kind: hc.pointing_scenario(tmp / kind, noise=kind == "noisy")
                     for kind in ("noisy", "noise-free")}

        print("## At 0.02 s, as docs/fmus.md compares them", flush=True)
        at_step = {}
        for kind, (ssd, ssp) in scenarios.items():
            ecos, master = ecos_run(ssp, STEP, stop), master_run(ssd, STEP, stop)
            one, whole = (replica_run(ssd, STEP, stop, n) for n in (1, CHAIN_DEPTH))
            (tmp / kind / "cli").mkdir()
            cli = ecos_cli_matches(ssp, ecos, stop, tmp / kind / "cli")
            at_step[kind] = {
                "ecos_against_master": against(ecos, master),
                "ecos_cli_against_api_abs": cli,
                "ecos_time_drift": ecos.time_drift,
                "replica_1_against_ecos": against(one, ecos),
                "replica_1_against_master": against(one, master),
                f"replica_{CHAIN_DEPTH}_against_master": against(whole, master),
                f"replica_{CHAIN_DEPTH}_against_ecos": against(whole, ecos),
            }
            print(f"\n{kind}: ecos's CSV equals its API run to {cli:.1e} (6 decimals "
                  f"written); ecos's time drifts {ecos.time_drift:.1e} s from k h\n")
            print(HEADER.replace("| run |", "| run, against the reference |"))
            print(row("ecos 0.02 s against master 0.02 s", at_step[kind]["ecos_against_master"]))
            print(row("ecos's algorithm (1 exchange) against ecos",
                      at_step[kind]["replica_1_against_ecos"]))
            print(row(f"ecos's algorithm, {CHAIN_DEPTH} exchanges, against master",
                      at_step[kind][f"replica_{CHAIN_DEPTH}_against_master"]))
            print(row(f"ecos's algorithm, {CHAIN_DEPTH} exchanges, against ecos",
                      at_step[kind][f"replica_{CHAIN_DEPTH}_against_ecos"]))
        results["at_0.02"] = at_step

        ssd, ssp = scenarios["noise-free"]
        print("\n## Noise-free: this master, the step halved", flush=True)
        masters, master_changes = halvings(lambda h: master_run(ssd, h, stop),
                                           args.tolerance, args.max_halvings, True)
        converged, previous = masters[-1], masters[-2]
        if master_changes[-1]["change"] >= args.tolerance:
            print(f"  not converged to {args.tolerance:g} within {args.max_halvings} "
                  f"halvings", flush=True)
        extrapolated = richardson(previous, converged)
        results["master_halvings"] = master_changes
        results["converged_step"] = converged.step
        results["converged_against_richardson"] = against(converged, extrapolated)

        print("\n## Noise-free: ecos, the step halved as far", flush=True)
        ecoses, ecos_changes = halvings(lambda h: ecos_run(ssp, h, stop), args.tolerance,
                                        len(masters) - 1, False)
        results["ecos_halvings"] = ecos_changes
        results["ecos_time_drift"] = {r.step: r.time_drift for r in ecoses}

        print(f"\n## Noise-free: each against the converged answer (this master at "
              f"{converged.step:g} s)\n")
        print(HEADER)
        lines, table = [], []
        for ecos, master in zip(ecoses, masters, strict=True):
            e, m = against(ecos, converged), against(master, converged)
            table.append({"step": ecos.step, "ecos": e, "master": m,
                          "ecos_wall_s": ecos.wall, "master_wall_s": master.wall})
            lines += [row(ecos.label, e)]
            if master is not converged:
                lines += [row(master.label, m)]
        print("\n".join(lines))
        print(row("the converged run against Richardson", results[
            "converged_against_richardson"]))
        # one limit? each method's own Richardson estimate, against the other's
        ecos_limit = richardson(ecoses[-2], ecoses[-1])
        results["ecos_limit_against_master_limit"] = against(ecos_limit, extrapolated)
        print(row("ecos's Richardson estimate against this master's", results[
            "ecos_limit_against_master_limit"]))
        results["against_converged"] = table

        # which stale link does what: ecos's algorithm with 2 exchanges gives the boom the
        # fresh torque but the APM a tip acceleration of the torque before it
        print(f"\n## Noise-free: ecos's algorithm by exchanges per step, against the "
              f"converged answer\n\n{HEADER}")
        results["exchanges_against_converged"] = {}
        for h in (STEP, STEP / 4):
            for levels in range(1, CHAIN_DEPTH + 1):
                diff = against(replica_run(ssd, h, stop, levels), converged)
                results["exchanges_against_converged"][f"{h:g} s, {levels}"] = diff
                print(row(f"{h:g} s, {levels} exchange(s)", diff), flush=True)

        print("\n## Noisy (the scenario as it is): this master, the step halved", flush=True)
        _, noisy_changes = halvings(lambda h: master_run(scenarios["noisy"][0], h, stop),
                                    args.tolerance, 3, False)
        results["noisy_master_halvings"] = noisy_changes
        # orders against the Richardson estimate: against the finest run itself the
        # last errors shrink too fast (its own error is in each of them)
        for kind, runs in (("ecos", ecoses), ("master", masters)):
            errors = [against(r, extrapolated)[TORQUE]["max"] for r in runs]
            results[f"{kind}_order"] = [math.log2(a / b) for a, b in
                                        itertools.pairwise(errors)]
            print(f"\n{kind}: the order of its torque error against the Richardson "
                  f"estimate, halving by halving: "
                  + ", ".join(f"{p:.2f}" for p in results[f"{kind}_order"]))

        out = ROOT / "benchmarks" / "results"
        out.mkdir(parents=True, exist_ok=True)
        picture = out / "ecos_compare.png"
        figure(ecoses[0], masters[0], converged, picture)
        if args.docs:
            shutil.copy(picture, ROOT / "docs" / "ecos-vs-master.png")
    (out / "ecos_compare.json").write_text(json.dumps(results, indent=2))
    print(f"\nwrote {out / 'ecos_compare.json'} and {picture}")


if __name__ == "__main__":
    main()
