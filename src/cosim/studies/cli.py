"""`cosim study` and `cosim study-plot`: the studies' thin face on the command line.

    cosim study orchestration/studies/NAME.toml [--workers N] [--scheduler ADDRESS]
                [--output DIR] [--no-progress] [--dry-run]
        Runs the study's missing runs on Dask into DIR/NAME/ (default results/NAME/), then
        draws its picture. A bad study file or argument: one line, exit status 2. If DIR/NAME
        cannot be written any more during the study, it goes on in a folder in $TMPDIR,
        says so, and exits 4.
    cosim study-plot RESULTS
        Draws the picture of a study's results folder (or its results.csv) again.
"""

from __future__ import annotations

import csv
import json
import signal
import sys
from pathlib import Path


def register(subparsers) -> None:
    study = subparsers.add_parser(
        "study", help="run a study (sweep, Monte Carlo) on Dask",
        description="Run every missing run of a study (orchestration/studies/*.toml) on "
        "Dask: a local cluster of one-thread workers, or an existing scheduler. Results go "
        "to OUTPUT/NAME/ as each run ends; running it again runs only what is missing.")
    study.add_argument("study_file", metavar="STUDY.toml",
                       help="the study file (TOML: scenario, design, seeds, metrics)")
    study.add_argument("--workers", type=int, default=None,
                       help="local worker processes (default: one per core)")
    study.add_argument("--scheduler", default=None, metavar="ADDRESS",
                       help="an existing Dask scheduler, tcp://host:8786")
    study.add_argument("--output", default="results",
                       help="parent folder of the study's folder (default results)")
    study.add_argument("--no-progress", action="store_true", help="no progress bar")
    study.add_argument("--dry-run", action="store_true",
                       help="check the study file, its design and FMUs, say what would run "
                       "(and what an earlier run in OUTPUT reuses); run and write nothing")
    study.set_defaults(func=run_study_command)
    plot = subparsers.add_parser(
        "study-plot", help="draw a study's results again",
        description="Draw the figures of a study's results folder again (the picture "
        "that fits the study: boundary, map or percentiles).")
    plot.add_argument("results", metavar="RESULTS",
                      help="the study's results folder (OUTPUT/NAME)")
    plot.set_defaults(func=plot_command)


def fail(message: str) -> int:
    print(f"cosim: {message}", file=sys.stderr)
    return 2


def run_study_command(args) -> int:
    from cosim.api import study_settings
    from cosim.errors import ParameterError
    from cosim.results import os_problem
    from cosim.ssp import ScenarioError
    from cosim.studies.dask_run import dry_run, run_study
    from cosim.studies.study import StudyError, read_study

    try:
        study = read_study(args.study_file)
    except (StudyError, ScenarioError) as error:
        return fail(str(error))
    try:
        settings = study_settings(study, args.output, args.workers, args.scheduler,
                                  not args.no_progress)
    except ParameterError as error:
        return fail(str(error))
    if args.dry_run:
        try:
            print("\n".join(dry_run(study, settings)))
        except ScenarioError as error:
            return fail(str(error))
        except OSError as error:
            return fail(os_problem(error))
        return 0
    try:
        outcome = run_study(study, settings)
    except KeyboardInterrupt as stop:  # before the runs started: nothing half-written
        print("cosim: interrupted", file=sys.stderr)
        return 128 + getattr(stop, "signum", signal.SIGINT)  # 130 Ctrl-C, 143 SIGTERM
    except ScenarioError as error:
        return fail(str(error))
    except OSError as error:
        if error.filename is not None or not args.scheduler:  # a file, not the network
            return fail(os_problem(error))
        return fail(f"cannot reach the scheduler {args.scheduler}: {error}")
    if outcome.resume:
        print(outcome.resume)
    print(f"{study.name}: {outcome.total} runs, {outcome.skipped} done before, "
          f"{outcome.ran} ran now ({outcome.model_failed} model-failed, {outcome.lost} lost: "
          f"retried on resume, {outcome.metric_failed} metric-failed) in "
          f"{outcome.wall_time_s:.1f} s"
          + (" - interrupted, finished runs kept" if outcome.interrupted else ""))
    print(f"results: {outcome.table}")
    if not outcome.interrupted:
        draw_folder(outcome.folder)
    if outcome.interrupted:
        return 128 + (outcome.stopped_by or signal.SIGINT)
    if outcome.moved:  # every run kept, but not where asked: say it last, exit 4
        print(f"cosim: {outcome.moved} (move it back to resume there)", file=sys.stderr)
        return 4
    return 0


def draw_folder(folder: Path) -> None:
    from cosim.studies import plots, store, summaries

    info = json.loads((folder / "study.json").read_text())
    rows = store.read_table(folder / "results.csv")
    settings = info.get("plot_settings", {})
    for line in summaries.report(info.get("plot", ""), rows, settings):
        print(line)
    for figure in plots.draw(info.get("plot", ""), rows, info, settings, folder):
        print(f"figure:  {figure}")


def plot_command(args) -> int:
    from cosim.results import os_problem
    from cosim.studies import store

    folder = Path(args.results)
    if folder.name == "results.csv":
        folder = folder.parent
    try:
        if not (folder / "study.json").is_file() or not (folder / "results.csv").is_file():
            return fail(f"{args.results}: not a study's results (no study.json and "
                        "results.csv)")
        try:
            info = json.loads((folder / "study.json").read_bytes().decode())
        except (UnicodeDecodeError, ValueError) as error:
            return fail(f"{folder / 'study.json'}: damaged, not JSON text ({error})")
        if not isinstance(info, dict) or not isinstance(info.get("plot", ""), str) or \
                not isinstance(info.get("plot_settings", {}), dict):
            return fail(f"{folder / 'study.json'}: damaged, not a study's description")
        try:
            store.read_table(folder / "results.csv")
        except (UnicodeDecodeError, csv.Error) as error:
            return fail(f"{folder / 'results.csv'}: damaged, not a UTF-8 CSV table ({error})")
        try:
            draw_folder(folder)
        except (KeyError, TypeError, ValueError, IndexError) as error:
            detail = f"no column {error}" if isinstance(error, KeyError) else str(error)
            return fail(f"{folder}: its results do not fit the plot "
                        f"'{info.get('plot', '')}' ({detail})")
    except OSError as error:
        return fail(os_problem(error))
    return 0
