"""The `cosim` command line.

    cosim deployment [--alpha A] [--stop-time S] [--step H] [--set name=value ...] [--output DIR]
        Runs the note's deployment from the TetherSpacecraft FMU in FMPy, writes the CSV
        and the note's Fig. 2 as PNG.
    cosim pointing-study [--output DIR]
        The antenna pointing loop's design analysis: Eq. (1) and the fragment's Fig. 2,
        the 1/10 rule (stability against f_a / f_n for both drives), the conclusion.
    cosim run orchestration/SCENARIO.ssd [--stop-time S] [--set instance.param=value ...]
              [--algorithm jacobi|gauss-seidel] [--output DIR]
        Runs an SSP scenario with this project's master; CSV and plots.
    cosim plot RESULT.csv
        Draws a result file's time histories (and pointing figures where they apply).
    cosim validate
        Validates every built FMU and every scenario in orchestration/.
    cosim info X.fmu
        Lists an FMU's variables.

Bad input gets one line naming the problem, and exit status 2.
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
import time
from pathlib import Path

import numpy as np

from cosim import plots, results
from cosim.scenarios import pack

ROOT = Path(__file__).resolve().parents[2]
DEFAULT_FMU_DIR = ROOT / "build" / "fmus"
DEPLOYMENT_OUTPUTS = ["tension", "in_plane_angle", "length", "length_rate", "n_particles",
                      "slack", "slack_segments", "att_roll", "att_pitch", "att_yaw",
                      "rate_roll", "rate_pitch", "rate_yaw", "constraint_error"]


class UsageError(Exception):
    """Bad input from the user: reported in one line, exit status 2."""


def parse_assignments(items: list[str]) -> dict[str, float]:
    values = {}
    for item in items:
        name, sep, text = item.partition("=")
        if not sep or not name:
            raise UsageError(f"--set expects name=value, got '{item}'")
        try:
            values[name] = float(text)
        except ValueError:
            raise UsageError(f"--set {name}: '{text}' is not a number") from None
    return values


def parse_instance_assignments(items: list[str]) -> dict[str, dict[str, float]]:
    out: dict[str, dict[str, float]] = {}
    for name, value in parse_assignments(items).items():
        instance, dot, param = name.partition(".")
        if not dot or not instance or not param:
            raise UsageError(f"--set expects instance.param=value, got '{name}'")
        out.setdefault(instance, {})[param] = value
    return out


class Progress:
    """A progress bar over simulated time, with the real-time factor; Ctrl-C stops the run
    at the next step and keeps what was recorded."""

    def __init__(self, stop_time: float, label: str):
        from tqdm import tqdm

        self.stop_time = stop_time
        # delay: a run that fails at once prints its one error line, no bar
        self.bar = tqdm(total=stop_time, unit="s sim", desc=label, dynamic_ncols=True, delay=0.5,
                        bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.0f}/{total:.0f} s "
                                   "[{elapsed}<{remaining}{postfix}]")
        self.start = time.perf_counter()
        self.last_update = 0.0
        self.interrupted = False
        self._previous = signal.signal(signal.SIGINT, self._on_interrupt)

    def _on_interrupt(self, signum, frame):
        self.interrupted = True

    def __call__(self, sim_time: float, *_) -> bool:
        now = time.perf_counter()
        if now - self.last_update > 0.2 or sim_time >= self.stop_time:
            self.bar.n = min(sim_time, self.stop_time)
            self.bar.set_postfix_str(f"{sim_time / max(now - self.start, 1e-9):,.0f}x real time",
                                     refresh=False)
            self.bar.refresh()
            self.last_update = now
        return not self.interrupted

    def close(self) -> None:
        self.bar.close()
        signal.signal(signal.SIGINT, self._previous)


def run_deployment(args) -> int:
    from fmpy import simulate_fmu

    fmu = Path(args.fmu_dir) / "TetherSpacecraft.fmu"
    if not fmu.is_file():
        raise UsageError(f"FMU not found: {fmu} (build it with `make fmus`)")
    params = {"alpha": args.alpha} | parse_assignments(args.set)
    known = _variable_names(fmu, causality="parameter")
    unknown = sorted(set(params) - known)
    if unknown:
        raise UsageError(f"unknown parameter(s) of TetherSpacecraft: {', '.join(unknown)}")
    if not (math.isfinite(args.stop_time) and args.stop_time > 0):
        raise UsageError(f"--stop-time must be > 0, got {args.stop_time}")
    if not (math.isfinite(args.step) and 0 < args.step <= args.stop_time):
        raise UsageError(f"--step must be in (0, stop time], got {args.step}")
    progress = Progress(args.stop_time, f"deployment alpha={params['alpha']:g}")
    started = time.perf_counter()
    try:
        result = simulate_fmu(str(fmu), stop_time=args.stop_time, output_interval=args.step,
                              start_values=params, output=DEPLOYMENT_OUTPUTS,
                              step_finished=progress, fmi_type="CoSimulation")
    except Exception as error:  # an FMU error: report in one line, keep nothing half-written
        progress.close()
        print(f"cosim: simulation failed: {error}", file=sys.stderr)
        return 1
    progress.close()
    wall = time.perf_counter() - started
    columns = {name: np.asarray(result[name], float) for name in result.dtype.names}
    out = Path(args.output)
    tag = f"deployment_alpha{params['alpha']:g}"
    metadata = {"scenario": "deployment", "fmu": str(fmu), "parameters": params,
                "stop_time": float(columns["time"][-1]), "requested_stop_time": args.stop_time,
                "communication_step": args.step, "wall_time_s": round(wall, 3),
                "interrupted": progress.interrupted}
    csv_path = results.write_csv(out / f"{tag}.csv", columns, metadata)
    png_path = plots.deployment_figure(
        columns, out / f"{tag}_fig2.png",
        f"Tethered payload deployment, alpha = {params['alpha']:g} (the note's Fig. 2)")
    _summarise(columns, wall, progress.interrupted)
    print(f"results: {csv_path}\nfigure:  {png_path}")
    return 130 if progress.interrupted else 0


def _summarise(columns, wall: float, interrupted: bool) -> None:
    t = columns["time"]
    slack = columns["slack"] > 0
    lines = [f"simulated {t[-1]:.0f} s in {wall:.1f} s ({t[-1] / max(wall, 1e-9):,.0f}x real time)"
             + (" - interrupted, partial results kept" if interrupted else ""),
             f"peak in-plane angle {np.degrees(columns['in_plane_angle'].max()):.1f} deg, "
             f"final length {columns['length'][-1]:.1f} m, "
             f"{int(columns['n_particles'][-1])} particles",
             "slack: " + (f"first at t = {t[np.argmax(slack)]:.0f} s, "
                          f"{slack.mean() * 100:.1f} % of samples" if slack.any() else "none")]
    print("\n".join(lines))


def _variable_names(fmu: Path, causality: str | None = None) -> set[str]:
    from fmpy import read_model_description

    md = read_model_description(str(fmu))
    return {v.name for v in md.modelVariables if causality is None or v.causality == causality}


def show_info(args) -> int:
    from fmpy import read_model_description

    fmu = Path(args.fmu)
    if not fmu.is_file():
        raise UsageError(f"FMU not found: {fmu}")
    md = read_model_description(str(fmu))
    print(f"{md.modelName}  (FMI {md.fmiVersion}, {md.generationTool})")
    if md.description:
        print(md.description)
    print(f"{'name':28} {'causality':11} {'type':8} {'unit':10} {'start':>12}  description")
    for v in md.modelVariables:
        print(f"{v.name:28} {v.causality:11} {v.type:8} {v.unit or '':10} "
              f"{v.start if v.start is not None else '':>12}  {v.description or ''}")
    return 0


def run_pointing_study(args) -> int:
    from tqdm import tqdm

    from cosim.adcs.drives import DRIVES
    from cosim.scenarios import pointing, pointing_study

    for fmu in pointing.FMUS.values():
        if not (Path(args.fmu_dir) / f"{fmu}.fmu").is_file():
            raise UsageError(f"FMU not found: {Path(args.fmu_dir) / fmu}.fmu (`make fmus`)")
    pointing.FMU_DIR = Path(args.fmu_dir)
    out = Path(args.output)
    ratios = {"subreflector": np.round(np.arange(0.05, 0.62, 0.05), 3),
              "main_reflector": np.round(np.arange(0.05, 0.42, 0.025), 3)}
    total = (len(pointing_study.FIG2_RATES_DEG) * len(pointing_study.FIG2_FREQUENCIES)
             + sum(len(r) for r in ratios.values()) + len(DRIVES))
    with tqdm(total=total, desc="pointing study", unit="run", dynamic_ncols=True) as bar:
        points = pointing_study.eq1_points(bar.update)
        figure1 = plots.eq1_figure(points, out / "pointing_eq1_fig2.png")
        results.write_csv(out / "pointing_eq1.csv",
                          {k: np.array([p[k] for p in points]) for k in points[0]},
                          {"study": "Eq. (1): rigid boom, ideal sensor, attitude ramp"})
        sweeps, limits, rows = {}, {}, []
        for key, drive in DRIVES.items():
            sweeps[drive.name] = pointing_study.stability_sweep(drive, ratios[key], bar.update)
        for drive in DRIVES.values():
            row = pointing_study.conclusion(drive)
            limits[drive.name] = row["limit_ratio"]
            rows.append(row)
            bar.update()
    figure2 = plots.sweep_figure(sweeps, limits, out / "pointing_ten_percent_rule.png")
    points = [p for s in sweeps.values() for p in s]
    results.write_csv(out / "pointing_sweep.csv",
                      {"drive": np.array([p.drive for p in points]),
                       "ratio": np.array([p.ratio for p in points]),
                       "peak_deg": np.array([p.peak_deg for p in points]),
                       "eq1_deg": np.array([p.eq1_deg for p in points]),
                       "spectral_radius": np.array([p.spectral_radius for p in points])},
                      {"study": "1/10 rule: flexible boom, 0.001 deg/s ramp from rest"})
    print("\nAt 0.001 deg/s, each drive at f_a = f_n / 10 (flexible boom, real sensor):")
    print(f"{'drive':16} {'f_n Hz':>7} {'f_a Hz':>7} {'Eq.1 deg':>10} {'peak deg':>10} "
          f"{'rms deg':>10} {'margin':>7} {'unstable at f_a/f_n':>20}")
    for r in rows:
        print(f"{r['drive']:16} {r['f_n']:7.1f} {r['f_a']:7.2f} {r['eq1_deg']:10.2e} "
              f"{r['peak_deg']:10.2e} {r['rms_deg']:10.2e} {r['margin']:7.2f} "
              f"{r['limit_ratio']:20.3f}")
    print(f"figures: {figure1}\n         {figure2}")
    return 0


def run_scenario(args) -> int:
    from fmpy.fmi1 import FMICallException

    from cosim.scenarios import runner
    from cosim.ssp import ScenarioError, read_ssd

    overrides = parse_instance_assignments(args.set)
    try:
        scenario = read_ssd(args.scenario)
        stop = args.stop_time if args.stop_time is not None else scenario.stop_time
        if not (math.isfinite(stop) and stop > scenario.start_time):
            raise UsageError(f"--stop-time must be after the start time, got {stop}")
        bars: list[Progress] = []

        def start_progress(scenario, stop_time):
            bars.append(Progress(stop_time, scenario.name))
            return bars[0]
        try:
            columns, metadata = runner.run(args.scenario, stop, overrides, args.algorithm,
                                           start_progress)
        finally:
            for bar in bars:
                bar.close()
    except ScenarioError as error:
        raise UsageError(str(error)) from None
    except FMICallException as error:
        raise UsageError(str(error)) from None
    out = Path(args.output)
    csv_path = results.write_csv(out / f"{scenario.name}.csv", columns, metadata)
    figures = draw(columns, scenario.name, out)
    print(f"simulated {columns['time'][-1]:.1f} s in {metadata['wall_time_s']:.1f} s"
          + (" - interrupted, partial results kept" if metadata["interrupted"] else ""))
    print(f"results: {csv_path}")
    for figure in figures:
        print(f"figure:  {figure}")
    return 130 if metadata["interrupted"] else 0


def draw(columns, name: str, out: Path) -> list[Path]:
    figures = [plots.time_histories(columns, out / f"{name}.png", name)]
    return figures + plots.pointing_figures(columns, out, name)


def plot_result(args) -> int:
    path = Path(args.result)
    if not path.is_file():
        raise UsageError(f"result not found: {path}")
    try:
        columns, _ = results.read_csv(path)
    except (ValueError, KeyError) as error:
        raise UsageError(f"{path}: not a cosim result ({error})") from None
    for figure in draw(columns, path.stem, path.parent):
        print(f"figure:  {figure}")
    return 0


def validate_all(args) -> int:
    from fmpy.validation import validate_fmu

    from cosim.scenarios import runner
    from cosim.ssp import ScenarioError, read_ssd

    failed = 0
    fmus = sorted(Path(args.fmu_dir).glob("*.fmu"))
    if not fmus:
        raise UsageError(f"no FMUs in {args.fmu_dir} (`make fmus` builds them)")
    for fmu in fmus:
        problems = validate_fmu(str(fmu))
        print(f"{fmu.name:28} " + ("valid" if not problems else "; ".join(problems)))
        failed += bool(problems)
    for ssd in sorted(Path(args.scenarios).glob("*.ssd")):
        try:
            system = runner.build_system(read_ssd(ssd))
            system.free()
            print(f"{ssd.name:28} valid ({len(system.instances)} components, "
                  f"{len(system.connections)} connections, no algebraic loop)")
        except (ScenarioError, ValueError) as error:
            print(f"{ssd.name:28} {error}")
            failed += 1
    return 1 if failed else 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="cosim", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    dep = sub.add_parser("deployment", help="run the note's deployment and draw its Fig. 2")
    dep.add_argument("--alpha", type=float, default=0.7)
    dep.add_argument("--stop-time", type=float, default=21600.0, help="s (default 21600)")
    dep.add_argument("--step", type=float, default=0.5,
                     help="communication and output step, s (default 0.5, the note's)")
    dep.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                     help="any TetherSpacecraft parameter, SI units")
    dep.add_argument("--output", default="results", help="folder for CSV and PNG")
    dep.add_argument("--fmu-dir", default=str(DEFAULT_FMU_DIR))
    dep.set_defaults(func=run_deployment)
    study = sub.add_parser("pointing-study", help="the antenna pointing loop's design analysis")
    study.add_argument("--output", default="results")
    study.add_argument("--fmu-dir", default=str(DEFAULT_FMU_DIR))
    study.set_defaults(func=run_pointing_study)
    run = sub.add_parser("run", help="run an SSP scenario")
    run.add_argument("scenario")
    run.add_argument("--stop-time", type=float, default=None)
    run.add_argument("--set", action="append", default=[], metavar="INSTANCE.PARAM=VALUE")
    run.add_argument("--algorithm", choices=["jacobi", "gauss-seidel"], default=None)
    run.add_argument("--output", default="results")
    run.set_defaults(func=run_scenario)
    plot = sub.add_parser("plot", help="draw a result CSV")
    plot.add_argument("result")
    plot.set_defaults(func=plot_result)
    check = sub.add_parser("validate", help="validate every built FMU and scenario")
    check.add_argument("--fmu-dir", default=str(DEFAULT_FMU_DIR))
    check.add_argument("--scenarios", default=str(ROOT / "orchestration"))
    check.set_defaults(func=validate_all)
    info = sub.add_parser("info", help="list an FMU's variables")
    info.add_argument("fmu")
    info.set_defaults(func=show_info)
    pack.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except UsageError as error:
        print(f"cosim: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
