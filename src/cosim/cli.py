"""cosim: co-simulation of a tethered-payload deployment and the antenna pointing loop it
disturbs (FMI 2.0 FMUs, SSP scenarios, this project's master).

    cosim run orchestration/SCENARIO.ssd [--stop-time S] [--set instance.param=value ...]
              [--algorithm jacobi|gauss-seidel] [--step-control none|richardson|indicator]
              [--trailing-interpolation linear|quadratic] [--error-outputs connected|all]
              [--sampled NAMES] [--early-return auto|always|never] [--event-mode on|off]
              [--output DIR]
        Runs an SSP scenario with this project's master; CSV and plots.
    cosim deployment [--alpha A] [--stop-time S] [--step H] [--set name=value ...] [--output DIR]
        Runs the note's deployment from the TetherSpacecraft FMU, writes the CSV and the
        note's Fig. 2 as PNG.
    cosim pointing-study [--output DIR]
        The antenna pointing loop's design analysis: Eq. (1) and the fragment's Fig. 2,
        the 1/10 rule (stability against f_a / f_n for both drives), the conclusion.
    cosim plot RESULT.csv
        Draws a result file's time histories (and pointing figures where they apply).
    cosim validate [PATH ...]
        Checks FMUs (fmpy validate) and scenarios (SSP 1.0 schema, everything a run checks,
        then the first output interval run); by default every built FMU and every scenario
        in orchestration/.
    cosim info X.fmu
        Lists an FMU's variables.

Exit status: 0 done; 1 `validate` found a problem; 2 bad input (one line on stderr naming
it, nothing run); 3 an FMU failed during the run (the CSV holds the results up to the
failure, marked `failed`); 4 the results could not be written to --output (its folder
went away during the run; one line names the file in $TMPDIR they were kept in); 130 / 143
stopped by Ctrl-C / SIGTERM (the results so far are written, marked `interrupted`).

Result files are written atomically (a temporary file, then renamed). While the CSV is
being written a further Ctrl-C or SIGTERM waits until it is complete; the figures, which
`cosim plot` can draw again, are abandoned on one.
"""

from __future__ import annotations

import argparse
import contextlib
import errno
import math
import os
import signal
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

# numpy, matplotlib, FMPy, Dask are imported by the commands that use them, so that
# `cosim --help` and argument refusals answer at once (benchmarks/cli_startup.py)

ROOT = Path(__file__).resolve().parents[2]
# COSIM_FMU_DIR: FMUs built elsewhere (`python -m cosim.fmi.build --out DIR`)
DEFAULT_FMU_DIR = Path(os.environ.get("COSIM_FMU_DIR") or ROOT / "build" / "fmus")
DEPLOYMENT_OUTPUTS = ["tension", "in_plane_angle", "length", "length_rate", "n_particles",
                      "slack", "slack_segments", "att_roll", "att_pitch", "att_yaw",
                      "rate_roll", "rate_pitch", "rate_yaw", "constraint_error"]
EXIT_OK, EXIT_PROBLEMS, EXIT_USAGE, EXIT_RUN_FAILED, EXIT_NOT_WRITTEN = 0, 1, 2, 3, 4
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class UsageError(Exception):
    """Bad input from the user: reported in one line, exit status 2."""


class Stopped(KeyboardInterrupt):
    """SIGINT or SIGTERM outside a run's loop: the command stops, cleaning up."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def _raise_stopped(signum, frame):
    raise Stopped(signum)


def parse_assignments(items: list[str], option: str = "--set") -> dict[str, str]:
    """name=value pairs, the value kept as text: its type (Real, Integer, Boolean) is the
    variable's, and the conversion is exact (cosim.ssp.typed_value)."""
    values = {}
    for item in items:
        name, sep, text = item.partition("=")
        name = name.strip()
        if not sep or not name or not text.strip():
            raise UsageError(f"{option} expects name=value, got '{item}'")
        if name in values:
            raise UsageError(f"{option} {name} is given twice ('{values[name]}', '{text}')")
        values[name] = text.strip()
    return values


def instance_overrides(parameters: dict[str, str]) -> dict[str, dict[str, str]]:
    """{"instance.param": value} as {instance: {param: value}} (cosim.api's rule, its
    refusal as the command's)."""
    from cosim import overrides

    try:
        return overrides.instance_overrides(parameters)
    except overrides.ParameterError as error:
        raise UsageError(str(error)) from None


class _Tracked:
    """stderr as the progress bar sees it: remembers whether a line is left open."""

    def __init__(self, stream):
        self.stream, self.open_line = stream, False

    def write(self, text: str) -> int:
        if text:
            self.open_line = not text.endswith("\n")
        return self.stream.write(text)

    def flush(self) -> None:
        self.stream.flush()


class Progress:
    """A progress bar over simulated time, with the real-time factor. Ctrl-C or SIGTERM
    stops the run at the next step and keeps what was recorded."""

    DELAY = 0.5  # s of wall time before the bar shows

    def __init__(self, stop_time: float, label: str, stops: StopRequests):
        from tqdm import tqdm

        self.stop_time = stop_time
        self.stream = _Tracked(sys.stderr)
        # delay: a run that fails at once prints its one error line, no bar
        self.bar = tqdm(total=stop_time, unit="s sim", desc=label, dynamic_ncols=True,
                        delay=self.DELAY,
                        file=self.stream,
                        bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.0f}/{total:.0f} s "
                                   "[{elapsed}<{remaining}{postfix}]")
        self.start = time.perf_counter()
        self.last_update = 0.0
        self.stops = stops

    @property
    def interrupted(self) -> bool:
        return self.stops.signal is not None

    def __call__(self, sim_time: float, *_) -> bool:
        now = time.perf_counter()
        if now - self.start < self.DELAY:  # refresh would draw the bar before its delay
            return not self.interrupted
        if now - self.last_update > 0.2 or sim_time >= self.stop_time:
            self.bar.n = min(sim_time, self.stop_time)
            self.bar.set_postfix_str(f"{sim_time / max(now - self.start, 1e-9):,.0f}x real time",
                                     refresh=False)
            self.bar.refresh()
            self.last_update = now
        return not self.interrupted

    def close(self) -> None:
        """Close the bar, ending its line (what follows starts on a line of its own)."""
        self.bar.close()
        if self.stream.open_line:
            self.stream.write("\n")
            self.stream.flush()


class StopRequests:
    """Ctrl-C and SIGTERM noted, not raised, while a run is loaded and stepped: loading
    finishes (no extracted FMU is left behind half-made), the run stops at its next step,
    and what was recorded is kept."""

    def __init__(self):
        self.signal: int | None = None

    def _on_signal(self, signum, frame):
        self.signal = self.signal or signum

    def __enter__(self) -> StopRequests:
        self._previous = {s: signal.signal(s, self._on_signal) for s in STOP_SIGNALS}
        return self

    def __exit__(self, *exc) -> None:
        for s, handler in self._previous.items():
            signal.signal(s, handler)


@contextlib.contextmanager
def signals_deferred() -> Iterator[None]:
    """A stop signal during the block waits for its end (the CSV is written whole)."""
    caught: list[int] = []
    previous = {s: signal.signal(s, lambda signum, frame: caught.append(signum))
                for s in STOP_SIGNALS}
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
    if caught:
        raise Stopped(caught[0])


# ---- runs -----------------------------------------------------------------------------
def _check_output(folder: str, names: list[str]) -> Path:
    from cosim import results

    problems = results.output_problems(Path(folder), names)
    if problems:
        raise UsageError("; ".join(problems))
    return Path(folder)


def _execute(scenario, stop: float, parameters: dict, settings, label: str,
             ) -> tuple[dict, dict, str | None]:
    """Run through the API (cosim.api.run) with a progress bar: the columns, the metadata,
    and the failure's one-line account (None if the run did not fail)."""
    from cosim import api

    bars: list[Progress] = []
    failure = None
    with StopRequests() as stops:
        def start_progress(scenario, stop_time):
            bars.append(Progress(stop_time, label, stops))
            return bars[0]
        try:
            result = api.run(scenario, stop, parameters, settings, progress=start_progress)
        except api.FmuError as error:
            result, failure = error.result, str(error)
        except api.ScenarioError as error:
            raise UsageError(str(error)) from None
        finally:
            for bar in bars:
                bar.close()
    columns, metadata = result.columns(), result.metadata
    signum = stops.signal
    metadata["interrupted"] = signum is not None
    if signum is not None:
        metadata["signal"] = signal.Signals(signum).name
    return columns, metadata, failure


def _finish(columns: dict, metadata: dict, failure: str | None, csv_path: Path,
            draw_figures: Callable[[], list[Path]]) -> int:
    """Write the CSV (whole, whatever signals come), then the figures; say where they are;
    the exit status."""
    from cosim import results

    with signals_deferred():  # and say where it is before a deferred signal stops us
        try:
            results.write_csv(csv_path, columns, metadata)
            lost = None
        except OSError as error:  # the folder went away or became unwritable in the run
            lost = error
        if failure is not None:
            print(f"cosim: {failure}", file=sys.stderr)
        print(f"simulated {columns['time'][-1]:.1f} s in {metadata['wall_time_s']:.1f} s"
              + (" - interrupted, partial results kept" if metadata["interrupted"] else "")
              + (f" - ended: {metadata['terminated']['message']}"
                 if metadata.get("terminated") else "")
              + (" - failed, results up to the failure kept" if failure else ""))
        if lost is not None:
            return _keep_elsewhere(csv_path, columns, metadata, lost)
        print(f"results: {csv_path}", flush=True)
    try:
        for figure in draw_figures():
            print(f"figure:  {figure}")
    except OSError as error:
        print(f"cosim: figures not drawn ({results.os_problem(error)}); the results are in "
              f"{csv_path} (`cosim plot` draws them)", file=sys.stderr)
        return EXIT_NOT_WRITTEN
    if failure is not None:
        return EXIT_RUN_FAILED
    if metadata["interrupted"]:
        return 128 + signal.Signals[metadata["signal"]].value
    return EXIT_OK


def _keep_elsewhere(csv_path: Path, columns: dict, metadata: dict, error: OSError) -> int:
    """The CSV could not be written where asked (its folder was removed, replaced by a
    file or made unwritable during the run): write it to a new file in the temporary
    folder ($TMPDIR) instead and say where, in one line; the figures are not drawn."""
    import tempfile

    from cosim import results

    folder = csv_path.parent
    why = (f"{folder} is no longer a folder" if folder.exists() and not folder.is_dir()
           else error.strerror or str(error))
    try:
        handle, name = tempfile.mkstemp(prefix=f"cosim-{csv_path.stem}-", suffix=".csv")
        os.close(handle)
        try:
            results.write_csv(Path(name), columns, metadata)
        except BaseException:
            os.unlink(name)
            raise
    except OSError as second:
        print(f"cosim: cannot write {csv_path} ({why}), nor a copy in "
              f"{tempfile.gettempdir()} ({second.strerror or second}): the results are lost",
              file=sys.stderr)
        return EXIT_NOT_WRITTEN
    print(f"cosim: cannot write {csv_path} ({why}); the results are kept in {name} "
          "(figures not drawn: `cosim plot` draws them)", file=sys.stderr)
    print(f"results: {name}", flush=True)
    return EXIT_NOT_WRITTEN


def run_scenario(args) -> int:
    parameters = parse_assignments(args.set)
    instance_overrides(parameters)  # its form refused before the scenario is read
    from cosim import api
    from cosim.ssp import component_names

    with _refused(), api.open_scenario(args.scenario) as scenario:
        stop = api.stop_time_of(scenario, args.stop_time)
        out = _check_output(args.output, [f"{scenario.name}{suffix}" for suffix in (
            ".csv", ".png", "_pointing_error.png", "_first_insertion.png")])
        settings = api.RunSettings(algorithm=args.algorithm, step_control=args.step_control,
                                   trailing_interpolation=args.trailing_interpolation,
                                   error_outputs=args.error_outputs,
                                   sampled=None if args.sampled is None else tuple(
                                       component_names(args.sampled)),
                                   early_return=args.early_return,
                                   event_mode=args.event_mode)
        columns, metadata, failure = _execute(scenario, stop, parameters, settings,
                                              scenario.name)
    _coupling_summary(metadata)
    return _finish(columns, metadata, failure, out / f"{scenario.name}.csv",
                   lambda: draw(columns, scenario.name, out, metadata.get("units")))


@contextlib.contextmanager
def _refused() -> Iterator[None]:
    """The API's refusals of bad input (cosim.errors.ScenarioError and its
    ParameterError) as the command's: one line, exit status 2."""
    from cosim.errors import ScenarioError

    try:
        yield
    except ScenarioError as error:
        raise UsageError(str(error)) from None


def _coupling_summary(metadata: dict) -> None:
    """The indicator's three worst connections, relative to their sources' ranges, and
    the step control's counts (docs/master.md)."""
    from cosim.master.estimate import describe, worst

    rated = worst(metadata.get("coupling_error", []))
    if rated:
        print("coupling error (largest, relative to the source's range):")
        for entry in rated:
            print(f"  {describe(entry)}")
    control = metadata.get("step_control")
    if control:
        print(f"step control: {control['accepted_steps']} steps accepted, "
              f"{control['rejected_steps']} rejected, {control['accepted_at_hmin']} at hmin; "
              f"steps {control['smallest_step']:.3g} to {control['largest_step']:.3g} s")


def run_deployment(args) -> int:
    from cosim import plots
    from cosim.fmu_archive import ArchiveError, check_fmu
    from cosim.scenarios import runner
    from cosim.ssp import Component, Scenario, ScenarioError, typed_value

    fmu = Path(args.fmu_dir) / "TetherSpacecraft.fmu"
    if not fmu.is_file():
        raise UsageError(f"FMU not found: {fmu} (build it with `make fmus`)")
    try:
        check_fmu(fmu)
    except ArchiveError as error:
        raise UsageError(str(error)) from None
    if not (math.isfinite(args.stop_time) and args.stop_time > 0):
        raise UsageError(f"--stop-time must be > 0, got {args.stop_time}")
    if not (math.isfinite(args.step) and 0 < args.step <= args.stop_time):
        raise UsageError(f"--step must be in (0, stop time], got {args.step}")
    params = {"alpha": args.alpha} | parse_assignments(args.set)
    try:
        alpha = typed_value("Real", params["alpha"], "alpha")
        scenario = Scenario(
            name="deployment", path=Path("deployment"),
            components={"tether": Component("tether", fmu)}, connections=[],
            start_time=0.0, stop_time=args.stop_time, base_step=args.step,
            output_interval=args.step, outputs=[("tether", n) for n in DEPLOYMENT_OUTPUTS])
        typed = runner.check_scenario(scenario, {"tether": params})["tether"]
    except ScenarioError as error:
        raise UsageError(str(error).replace("tether.", "")) from None
    tag = f"deployment_alpha{alpha:g}"
    out = _check_output(args.output, [f"{tag}.csv", f"{tag}_fig2.png"])
    columns, metadata, failure = _execute(scenario, args.stop_time,
                                          {f"tether.{k}": v for k, v in params.items()}, None,
                                          f"deployment alpha={alpha:g}")
    columns = {name.removeprefix("tether."): values for name, values in columns.items()}
    if "units" in metadata:
        metadata["units"] = {name.removeprefix("tether."): unit
                             for name, unit in metadata["units"].items()}
    metadata = {"scenario": "deployment", "fmu": str(fmu), "parameters": typed,
                "requested_stop_time": args.stop_time, "communication_step": args.step
                } | metadata

    def figures() -> list[Path]:
        _summarise(columns)
        return [plots.deployment_figure(
            columns, out / f"{tag}_fig2.png",
            f"Tethered payload deployment, alpha = {alpha:g} (the note's Fig. 2)")]
    return _finish(columns, metadata, failure, out / f"{tag}.csv", figures)


def _summarise(columns) -> None:
    import numpy as np

    t = columns["time"]
    slack = columns["slack"] > 0
    print(f"peak in-plane angle {np.degrees(np.nanmax(columns['in_plane_angle'])):.1f} deg, "
          f"final length {columns['length'][-1]:.1f} m, "
          f"{int(columns['n_particles'][-1])} particles")
    print("slack: " + (f"first at t = {t[np.argmax(slack)]:.0f} s, "
                       f"{slack.mean() * 100:.1f} % of samples" if slack.any() else "none"))


def draw(columns, name: str, out: Path, units: dict | None = None) -> list[Path]:
    """What `cosim run` and `cosim plot` draw (cosim.api.Result.plot too), in `units`
    (column -> unit, as the run's metadata give them)."""
    from cosim import plots

    figures = [plots.time_histories(columns, out / f"{name}.png", name, units)]
    return figures + plots.pointing_figures(columns, out, name, units)


# ---- the other commands ---------------------------------------------------------------
def _model_description(path: Path):
    from cosim.fmu_archive import ArchiveError, check_fmu

    try:  # not a zip, unsafe members, no modelDescription.xml, a broken one, ...
        return check_fmu(path, versions=("2.0", "3.0"))
    except ArchiveError as error:
        raise UsageError(str(error)) from None


def show_info(args) -> int:
    md = _model_description(Path(args.fmu))
    print(f"{md.modelName}  (FMI {md.fmiVersion}, {md.generationTool})")
    if md.description:
        print(md.description)
    types = [variable_type(v) for v in md.modelVariables]
    width = max([8, *map(len, types)])  # an FMI 3 array's type is wider: Float64[3]
    print(f"{'name':28} {'causality':11} {'type':{width}} {'unit':10} {'start':>12}  "
          "description")
    for v, kind in zip(md.modelVariables, types, strict=True):
        print(f"{v.name:28} {v.causality:11} {kind:{width}} {v.unit or '':10} "
              f"{v.start if v.start is not None else '':>12}  {v.description or ''}")
    return EXIT_OK


def variable_type(variable) -> str:
    """The variable's type, with an FMI 3 array's dimensions: Float64[3] (a dimension set
    by a structural parameter shows its value reference: Float64[vr 5])."""
    dimensions = getattr(variable, "dimensions", None) or []
    if not dimensions:
        return variable.type
    sizes = [str(d.start) if d.start is not None else f"vr {d.valueReference}"
             for d in dimensions]
    return f"{variable.type}[{', '.join(sizes)}]"


def run_pointing_study(args) -> int:
    import numpy as np
    from tqdm import tqdm

    from cosim import plots, results
    from cosim.adcs.drives import DRIVES
    from cosim.scenarios import pointing, pointing_study

    for fmu in pointing.FMUS.values():
        if not (Path(args.fmu_dir) / f"{fmu}.fmu").is_file():
            raise UsageError(f"FMU not found: {Path(args.fmu_dir) / fmu}.fmu (`make fmus`)")
    pointing.FMU_DIR = Path(args.fmu_dir)
    out = _check_output(args.output, ["pointing_eq1_fig2.png", "pointing_eq1.csv",
                                      "pointing_ten_percent_rule.png", "pointing_sweep.csv"])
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
    return EXIT_OK


def plot_result(args) -> int:
    from cosim import results

    path = Path(args.result)
    if not path.is_file():
        raise UsageError(f"result not found: {path}")
    try:
        columns, metadata = results.read_csv(path)
    except (ValueError, UnicodeDecodeError) as error:
        raise UsageError(f"{path}: not a cosim result ({error})") from None
    if "time" not in columns:
        raise UsageError(f"{path}: not a cosim result (no 'time' column)")
    if not len(columns["time"]):
        raise UsageError(f"{path}: no rows to draw")
    _check_output(str(path.parent), [f"{path.stem}.png"])
    units = metadata.get("units")  # a CSV from before units were recorded has none
    for figure in draw(columns, path.stem, path.parent,
                       units if isinstance(units, dict) else None):
        print(f"figure:  {figure}")
    return EXIT_OK


def validate_all(args) -> int:
    """Each FMU: fmpy's validation. Each scenario: the SSP schema, then everything `run`
    checks (`runner.check`: names, types, steps, the output grid, the FMUs' own refusal
    of the parameter values, and its first output interval run: a step an FMU refuses)."""
    from fmpy.validation import validate_fmu

    from cosim.api import fmu_problems
    from cosim.fmu_archive import ArchiveError, check_fmu
    from cosim.scenarios import runner
    from cosim.ssp import ScenarioError, read_ssd

    if args.paths:
        paths = [Path(p) for p in args.paths]
        for path in paths:
            if not path.is_file() or path.suffix not in (".fmu", ".ssd"):
                raise UsageError(f"not an .fmu or .ssd file: {path}")
            if path.suffix == ".fmu":
                try:  # a file that is no FMU archive at all is bad input, not a finding
                    check_fmu(path, versions=("2.0", "3.0"))
                except ArchiveError as error:
                    raise UsageError(str(error)) from None
    else:
        paths = sorted(Path(args.fmu_dir).glob("*.fmu"))
        if not paths:
            raise UsageError(f"no FMUs in {args.fmu_dir} (`make fmus` builds them)")
        paths += sorted(Path(args.scenarios).glob("*.ssd"))
    failed = 0
    for path in paths:
        if path.suffix == ".fmu":
            try:
                problems = validate_fmu(str(path))
            except Exception as error:  # not a zip, or no model description
                problems = [f"not an FMU ({error or type(error).__name__})"]
            verdict = "valid" if not problems else "; ".join(problems)
        else:
            try:
                if problems := fmu_problems(read_ssd(path)):  # before anything is extracted
                    raise ScenarioError("; ".join(problems))
                _, instances, connections = runner.check(path)
                problems = []
                verdict = (f"valid (SSP 1.0 schema; {instances} components, {connections} "
                           "connections, no algebraic loop; its first output interval runs)")
            except ScenarioError as error:
                problems = [str(error)]
                verdict = str(error)
        print(f"{path.name:28} {verdict}")
        failed += bool(problems)
    return EXIT_PROBLEMS if failed else EXIT_OK


# ---- the parser -----------------------------------------------------------------------
class Parser(argparse.ArgumentParser):
    """argparse, with its complaints as UsageError: one line, exit status 2."""

    def error(self, message: str):
        raise UsageError(f"{self.prog}: {message} (see {self.prog} --help)")


FMU_DIR_HELP = f"folder of the built FMUs (default {DEFAULT_FMU_DIR})"
OUTPUT_HELP = ("folder for the CSV and PNG files, created if missing, checked before the "
               "run (default results)")


def register_run(sub) -> None:
    run = sub.add_parser("run", help="run an SSP scenario (.ssd) with this master",
                         description="Run an SSP 1.0 scenario with this project's master; "
                                     "write SCENARIO.csv and its figures.")
    run.add_argument("scenario", help="the .ssd file, e.g. orchestration/mission.ssd, or "
                                      "an .ssp archive `cosim pack` wrote")
    run.add_argument("--stop-time", type=float, default=None, metavar="S",
                     help="simulated time to stop at, s (default: the scenario's "
                          "DefaultExperiment stopTime)")
    run.add_argument("--set", action="append", default=[], metavar="INSTANCE.PARAM=VALUE",
                     help="a parameter or input start value of one component, in the FMU's "
                          "SI units, overriding its .ssv; an Integer must be whole and 32-bit,"
                          " a Boolean true/false/1/0; repeat for several (default: none)")
    run.add_argument("--algorithm", choices=["jacobi", "gauss-seidel"], default=None,
                     help="the coupling scheme (default: the scenario's, from its "
                          "org.cosim.run annotation, else jacobi)")
    run.add_argument("--step-control", choices=["none", "richardson", "indicator"],
                     default=None,
                     help="control the communication step by the coupling error: "
                          "richardson (step doubling, needs FMUs that roll back) or indicator"
                          " (no rollback); docs/master.md (default: the scenario's, from its "
                          "org.cosim.run annotation, else none: its fixed step)")
    run.add_argument("--trailing-interpolation", choices=["linear", "quadratic"], default=None,
                     help="under step control, how a fixed-period part reads the adaptive "
                          "outputs inside a step: along the line or the parabola through the "
                          "last three points (quadratic needs linear extrapolation); "
                          "docs/master.md (default: the scenario's, else linear)")
    run.add_argument("--error-outputs", choices=["connected", "all"], default=None,
                     help="which outputs the indicator's norm takes: the connected ones, or "
                          "also the adaptive parts' unconnected Real outputs (default: the "
                          "scenario's, else connected)")
    run.add_argument("--sampled", default=None, metavar="NAMES",
                     help="under step control, the components (comma-separated) that keep "
                          "their fixed period and trail the rest (default: the scenario's)")
    run.add_argument("--early-return", choices=["auto", "always", "never"], default=None,
                     help="FMI 3.0: allow the FMUs declaring mightReturnEarlyFromDoStep to "
                          "return early from a step at their events: auto (those that do "
                          "not announce them, none under step control), always or never; "
                          "docs/fmi3.md (default: the scenario's earlyReturn, else auto)")
    run.add_argument("--event-mode", choices=["on", "off"], default=None,
                     help="FMI 3.0: use Event Mode on the FMUs declaring hasEventMode (on) "
                          "or not (off); docs/fmi3.md (default: the scenario's eventMode, "
                          "else on)")
    run.add_argument("--output", default="results", metavar="DIR", help=OUTPUT_HELP)
    run.set_defaults(func=run_scenario)


def register_deployment(sub) -> None:
    dep = sub.add_parser("deployment", help="run the note's deployment and draw its Fig. 2",
                         description="Run the tether deployment from the TetherSpacecraft FMU "
                                     "alone and draw the note's Fig. 2.")
    dep.add_argument("--alpha", default="0.7", metavar="A",
                     help="the deployment rate parameter alpha, dimensionless (default 0.7, "
                          "the note's)")
    dep.add_argument("--stop-time", type=float, default=21600.0, metavar="S",
                     help="simulated time, s (default 21600, the note's 6 h)")
    dep.add_argument("--step", type=float, default=0.5, metavar="H",
                     help="communication and output step, s (default 0.5, the note's)")
    dep.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                     help="any TetherSpacecraft parameter, SI units (`cosim info` lists them; "
                          "default: the FMU's); repeat for several")
    dep.add_argument("--output", default="results", metavar="DIR", help=OUTPUT_HELP)
    dep.add_argument("--fmu-dir", default=str(DEFAULT_FMU_DIR), metavar="DIR",
                     help=FMU_DIR_HELP)
    dep.set_defaults(func=run_deployment)


def register_pointing_study(sub) -> None:
    study = sub.add_parser("pointing-study", help="the antenna pointing loop's design analysis",
                           description="Eq. (1) and the fragment's Fig. 2, the 1/10 rule and "
                                       "the conclusion, from the assembled FMUs (about 40 s).")
    study.add_argument("--output", default="results", metavar="DIR", help=OUTPUT_HELP)
    study.add_argument("--fmu-dir", default=str(DEFAULT_FMU_DIR), metavar="DIR",
                       help=FMU_DIR_HELP)
    study.set_defaults(func=run_pointing_study)


def register_plot(sub) -> None:
    plot = sub.add_parser("plot", help="draw a result CSV again",
                          description="Draw a result CSV's time histories (related columns "
                                      "share a panel, constant ones are listed) and the "
                                      "pointing figures where they apply, beside the CSV.")
    plot.add_argument("result", help="a CSV written by cosim run or cosim deployment")
    plot.set_defaults(func=plot_result)


def register_validate(sub) -> None:
    check = sub.add_parser("validate", help="check FMUs and scenarios",
                           description="Check FMUs (fmpy validate) and scenarios (SSP 1.0 "
                                       "schema, all a run checks, then the first output "
                                       "interval run). Exit status 1 if any is not valid.")
    check.add_argument("paths", nargs="*", metavar="PATH",
                       help=".fmu or .ssd files (default: every FMU in --fmu-dir and every "
                            "scenario in --scenarios)")
    check.add_argument("--fmu-dir", default=str(DEFAULT_FMU_DIR), metavar="DIR",
                       help=FMU_DIR_HELP)
    check.add_argument("--scenarios", default=str(ROOT / "orchestration"), metavar="DIR",
                       help=f"folder of .ssd scenarios (default {ROOT / 'orchestration'})")
    check.set_defaults(func=validate_all)


def register_info(sub) -> None:
    info = sub.add_parser("info", help="list an FMU's variables",
                          description="List an FMU's variables: causality, type (an FMI 3 "
                                      "array's with its dimensions: Float64[3]), unit, start "
                                      "value and description.")
    info.add_argument("fmu", help="the .fmu file")
    info.set_defaults(func=show_info)


def register_pack(sub) -> None:
    from cosim.scenarios import pack  # light: its heavy imports are inside its functions

    pack.register(sub)


# One line per command: a module with its own commands adds its `register` here.
def register_study(sub) -> None:
    from cosim.studies.cli import register  # the studies' own commands (Dask inside)

    register(sub)


COMMANDS = [register_run, register_deployment, register_pointing_study, register_plot,
            register_validate, register_info, register_pack, register_study]


def build_parser() -> argparse.ArgumentParser:
    lines = __doc__.split("\n\n")
    parser = Parser(prog="cosim", description=" ".join(lines[0].split()),
                    epilog=" ".join(lines[2].split()),
                    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for register in COMMANDS:
        register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    previous = signal.signal(signal.SIGTERM, _raise_stopped)  # as SIGINT: clean up, stop
    try:
        args = build_parser().parse_args(argv)
        return args.func(args)
    except UsageError as error:
        print(f"cosim: {error}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as error:
        if error.errno != errno.ENAMETOOLONG:
            raise
        from cosim.results import os_problem

        print(f"cosim: {os_problem(error)}", file=sys.stderr)  # a path given, or one made
        return EXIT_USAGE  # from it (an output's name, its temporary name)
    except Stopped as stop:
        print(f"cosim: stopped by {signal.Signals(stop.signum).name}", file=sys.stderr)
        return 128 + stop.signum
    except KeyboardInterrupt:
        print("cosim: stopped by SIGINT", file=sys.stderr)
        return 128 + signal.SIGINT
    finally:
        signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    sys.exit(main())
