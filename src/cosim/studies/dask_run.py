"""Running a study on Dask (dask.distributed): a LocalCluster of single-threaded worker
processes, one per core, or an existing cluster by its scheduler's address.

1. Read the design; write design.csv and study.json; find the runs already done
   (runs/ID.json) and keep only the others.
2. Start (or connect to) the cluster. The bundle (scenario files and FMUs as bytes) goes to
   the workers once, as a worker plugin: each worker, and any that joins or restarts later,
   writes it into its own local directory.
3. Submit one task per missing run, keyed by the run's ID (so Dask never merges two runs,
   and a run's seed is in its arguments, not left to Dask's purity).
4. As each finishes, write its row (runs/ID.json), then the study's table, atomically, and
   move the progress bar (done, failed, remaining, ETA).
5. A run whose worker process died (a segfault in native code) comes back as KilledWorker:
   it is recorded as lost, "worker died", with the worker it died on, and the study goes
   on; so is a run whose connection was lost or whose task was cancelled (preemption).
   A lost run is retried when the study is run again; a model failure is final. For that
   to blame the run that crashed and no neighbour, the scheduler must run with
   `distributed.scheduler.allowed-failures = 0` (no retry of a task whose worker died) and
   `worker-saturation = 1.0` (a one-thread worker holds only the task it runs). The
   LocalCluster is made so; for an existing scheduler this module says so if it is not.
6. Ctrl-C cancels the runs in flight and keeps every finished one; the next run of the
   study resumes with the missing runs.
"""

from __future__ import annotations

import functools
import logging
import math
import os
import signal
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from cosim.studies import execute
from cosim.studies.store import StudyFolder
from cosim.studies.study import Run, Study

SCHEDULER_SCHEMES = ("tcp", "tls", "ws", "wss", "ucx")  # Dask's comms that reach a cluster
SCHEDULER_CONFIG = {"distributed.scheduler.allowed-failures": 0,
                    "distributed.scheduler.worker-saturation": 1.0}
WORKER_DIED = "worker died"


@dataclass
class StudySettings:
    output: Path
    workers: int | None = None  # LocalCluster worker processes (default: one per core)
    scheduler: str | None = None  # an existing cluster, tcp://host:8786
    progress: bool = True

    def problems(self) -> list[str]:
        out = []
        if self.workers is not None and self.workers < 1:
            out.append(f"--workers must be >= 1, got {self.workers}")
        if self.workers is not None and self.scheduler:
            out.append("--workers and --scheduler exclude each other (the cluster has its "
                       "own workers)")
        if self.scheduler is not None and (problem := scheduler_problem(self.scheduler)):
            out.append(problem)
        return out


def scheduler_problem(address: str) -> str | None:
    """What is wrong with a scheduler address, before Dask is asked (it raises a
    ValueError deep in its connect for a bad port or scheme, and waits on no host)."""
    from urllib.parse import urlsplit

    expect = f"--scheduler expects an address like tcp://host:8786, got '{address}'"
    scheme, sep, rest = address.partition("://")
    if not sep:
        return expect
    if scheme not in SCHEDULER_SCHEMES:
        return (f"--scheduler '{address}': unknown scheme '{scheme}' (Dask's are "
                f"{', '.join(SCHEDULER_SCHEMES)})")
    try:
        parts = urlsplit(f"tcp://{rest}")
        port = parts.port
    except ValueError as error:  # not a number, out of 0-65535, a broken [IPv6]
        return f"--scheduler '{address}': bad port or host ({error})"
    if not parts.hostname:
        return f"--scheduler '{address}': no host (an address like tcp://host:8786)"
    if port is not None and port < 1:
        return f"--scheduler '{address}': port {port} is not in 1-65535"
    if parts.path or parts.query or parts.fragment or parts.username is not None:
        return expect
    return None


@dataclass
class StudyOutcome:
    folder: Path
    table: Path
    total: int
    skipped: int  # already done before this call
    ran: int = 0
    failed: int = 0  # every class below
    model_failed: int = 0  # final
    lost: int = 0  # retried on resume
    metric_failed: int = 0  # the simulation kept, the metric recomputed on resume
    recomputed: int = 0  # metrics recomputed from stored raw results, no run
    stale: int = 0  # stored runs from other inputs or metrics without raw results: rerun
    resume: str = ""  # the line that says what resuming found
    moved: str = ""  # why the output folder was left mid-study for one in $TMPDIR

    def count(self, status: str) -> None:
        self.ran += 1
        self.failed += status != "ok"
        self.model_failed += status in ("model-failed", "failed")
        self.lost += status == "lost"
        self.metric_failed += status == "metric-failed"
    interrupted: bool = False
    stopped_by: int = 0  # the signal that interrupted it: SIGINT (Ctrl-C) or SIGTERM
    wall_time_s: float = 0.0
    startup_s: float = 0.0  # cluster start or connection, and the bundle's shipping


def dry_run(study: Study, settings: StudySettings) -> list[str]:
    """What `cosim study` would do, without running or writing anything: the study file,
    its design and its preflight checked as a real run checks them, and, where the output
    folder holds an earlier run of it, what resuming would reuse, recompute and rerun."""
    bundle = study.bundle()
    runs = study.design(bundle)
    preflight(study, bundle, runs)
    folder = StudyFolder(Path(settings.output), study, bundle, runs)
    cases = len({run.case for run in runs})
    lines = [f"{study.name}: {len(runs)} runs ({cases} case{'s' * (cases != 1)}), "
             f"stop time {max(run.stop_time for run in runs):g} s; the FMUs and metrics "
             f"check out; results would go to {folder.out}"]
    if folder.runs_dir.is_dir():
        plan = folder.plan(study.metrics_hash())
        lines.append(plan.line())
        lines.append(f"would run {len(plan.todo)} of {len(runs)}")
    else:
        lines.append(f"would run all {len(runs)} (no earlier results in {folder.out})")
    return lines


def run_study(study: Study, settings: StudySettings,
              warn: Callable[[str], None] = lambda m: print(f"cosim: {m}", file=sys.stderr),
              say: Callable[[str], None] = lambda m: print(m, flush=True),
              ) -> StudyOutcome:
    started = time.perf_counter()
    bundle = study.bundle()
    runs = study.design(bundle)
    preflight(study, bundle, runs)
    folder = StudyFolder(Path(settings.output), study, bundle, runs)
    folder.prepare()
    metrics_hash = study.metrics_hash()
    plan = folder.plan(metrics_hash)
    done, todo = plan.done, plan.todo
    for run in plan.recompute:  # the simulation is kept: only its metrics again
        done[run.id] = recomputed_row(folder, run, done[run.id], study, metrics_hash)
        folder.record(done[run.id])
    table = folder.write_table(done)
    outcome = StudyOutcome(folder.out, table, len(runs), len(runs) - len(todo),
                           recomputed=len(plan.recompute), stale=plan.stale,
                           resume=plan.line())
    if not todo:
        outcome.wall_time_s = time.perf_counter() - started
        return outcome
    with cluster_client(settings, warn) as client:
        say(dashboard_line(client))
        client.register_plugin(execute.BundlePlugin(bundle))
        outcome.startup_s = time.perf_counter() - started
        with Progress(len(runs), outcome.skipped, settings.progress, study.name) as bar:
            futures = {client.submit(execute.run_on_worker, bundle.digest, run, study.metrics,
                                     metrics_hash, study.keep_raw,
                                     key=f"cosim-run-{run.id}", retries=0): run
                       for run in todo}
            try:
                for row in finished_rows(futures):
                    # the table keeps rows without their raw results: memory stays flat
                    done[row["id"]] = {k: v for k, v in row.items() if k != "raw"}
                    keep(folder, row, done, outcome, warn)
                    outcome.count(row["status"])
                    bar.advance(row["status"])
            except KeyboardInterrupt as stop:  # cosim.cli.Stopped for SIGTERM
                outcome.interrupted = True
                outcome.stopped_by = getattr(stop, "signum", signal.SIGINT)
                client.cancel(list(futures))
    outcome.wall_time_s = time.perf_counter() - started
    return outcome


def keep(folder: StudyFolder, row: dict, done: dict[str, dict], outcome: StudyOutcome,
         warn: Callable[[str], None]) -> None:
    """Record a finished run and the table; if the output folder cannot be written any
    more, go on in one in $TMPDIR (said once, exit 4), so the runs still to finish are
    not lost with it."""
    try:
        folder.record(row)
        folder.write_table(done)
    except OSError as error:
        if outcome.moved:
            raise  # the fallback folder failed too: nothing left to write to
        where = folder.out
        outcome.folder = folder.relocate(error, done | {row["id"]: row})
        outcome.table = folder.table_path
        outcome.moved = (f"cannot write {error.filename or where} "
                         f"({error.strerror or error}); the study goes on in {folder.out}")
        warn(outcome.moved)


def recomputed_row(folder: StudyFolder, run: Run, row: dict, study: Study,
                   metrics_hash: str) -> dict:
    """The stored run with its metrics computed again from its raw results."""
    try:
        raw = folder.read_raw(run)
    except Exception as error:  # a damaged .npz: the metric cannot be computed
        return row | {"status": "metric-failed", "metrics": {},
                      "message": f"raw results unreadable: {type(error).__name__}: {error}",
                      "metrics_sha256": metrics_hash}
    return row | execute.measure(run, study.metrics, raw, metrics_hash)


def section(study: Study, case, key: str) -> str:
    """The study file's section that gave the override `key` ('instance.param', or an
    instance's name: the first of its parameters found)."""
    sections = [(study.seed_parameters, "[replicates] seed_parameters"),
                (study.derived, "[derived]"), (study.parameters, "[design.parameters]"),
                (case.fixed, f"case '{case.name}'"), (study.fixed, "[fixed]")]
    for names, name in sections:  # the later the section, the stronger its value
        if key in names or any(n.startswith(f"{key}.") for n in names):
            return name
    return "the study"


def preflight(study: Study, bundle, runs: list[Run]) -> None:
    """Before any cluster starts: the first run of each case names only parameters its
    FMUs have, and every metric reduces a variable the scenario records (ScenarioError)."""
    from cosim.fmu_archive import ArchiveError, check_fmu
    from cosim.scenarios import runner
    from cosim.ssp import ScenarioError, read_ssd

    for case in study.cases:
        first = next(r for r in runs if r.case == case.name)
        scenario = read_ssd(bundle.root / first.scenario)
        for name, component in scenario.components.items():  # before any is extracted
            if component.source.is_file():
                try:
                    check_fmu(component.source)
                except ArchiveError as error:
                    raise ScenarioError(f"{error} (component {name})") from None
        runner.check_scenario(scenario, first.overrides,
                             functools.partial(section, study, case))
        for instance, params in first.overrides.items():  # TOML true is no Real
            variables = {v.name: v for v in runner._description(
                scenario.components[instance]).modelVariables}
            for param, value in params.items():
                if isinstance(value, bool) and variables[param].type != "Boolean":
                    raise ScenarioError(f"{instance}.{param}: {str(value).lower()} given for "
                                        f"a {variables[param].type} parameter (a number)")
        recorded = {f"{e}.{v}" for e, v in scenario.outputs}
        for metric in study.metrics:
            for name in filter(None, (metric.variable, metric.counter)):
                if name not in recorded:
                    raise ScenarioError(f"metric {metric.name}: {name} is not recorded by "
                                        f"{scenario.path.name} (its outputs: "
                                        f"{', '.join(sorted(recorded))})")


def finished_rows(futures: dict):
    """Each run's row as it finishes; a run that did not come back becomes a lost row."""
    from distributed import as_completed

    for future in as_completed(futures):
        run: Run = futures[future]
        try:
            yield future.result()
        except BaseException as error:
            if isinstance(error, KeyboardInterrupt | SystemExit | GeneratorExit):
                raise  # GeneratorExit: closed after an interrupt, nothing more to yield
            yield failure_row(run, error)
        finally:
            future.release()


def failure_row(run: Run, error: BaseException) -> dict:
    """A task's exception as a row: the infrastructure's (a dead worker, a lost connection,
    a cancelled or timed-out task) is a lost run, retried on resume; anything else came
    from the run itself and is final."""
    import asyncio
    import concurrent.futures

    from distributed.comm.core import CommClosedError
    from distributed.scheduler import KilledWorker

    if isinstance(error, KilledWorker):
        worker = getattr(error, "last_worker", None)
        name = getattr(worker, "name", None) or getattr(worker, "address", None) or worker
        return execute.lost_row(run, WORKER_DIED, None if name is None else str(name))
    lost = (CommClosedError, OSError, TimeoutError, asyncio.CancelledError,
            concurrent.futures.CancelledError)
    if isinstance(error, lost):
        return execute.lost_row(run, f"lost: {type(error).__name__}: {error}", None)
    return execute.failed_row(run, f"{type(error).__name__}: {error}", math.nan)


class cluster_client:  # noqa: N801 - used as a context manager, like open()
    """A Client on the LocalCluster this makes, or on the scheduler given."""

    def __init__(self, settings: StudySettings, warn: Callable[[str], None]):
        self.settings, self.warn = settings, warn
        self.cluster = self.client = None

    def __enter__(self):
        import dask
        from distributed import Client, LocalCluster

        if self.settings.scheduler:
            self.client = Client(self.settings.scheduler, timeout="20s")
            check_scheduler(self.client, self.warn)
            return self.client
        # Ctrl-C at a terminal reaches the whole process group: the worker processes,
        # started with SIGINT ignored, keep it ignored and finish or drop their run as the
        # client says, instead of dying and being recorded as "worker died"
        previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
        try:
            with dask.config.set(SCHEDULER_CONFIG):
                self.cluster = LocalCluster(
                    n_workers=self.settings.workers or os.cpu_count() or 1,
                    threads_per_worker=1, processes=True, dashboard_address=":0",
                    silence_logs=logging.ERROR)
        finally:
            signal.signal(signal.SIGINT, previous)
        self.client = Client(self.cluster)
        return self.client

    def __exit__(self, *exc):
        if self.client is not None:
            self.client.close()
        if self.cluster is not None:
            self.cluster.close()
        return False


def dashboard_line(client) -> str:
    """One line: the scheduler's dashboard, or that it has none. Dask reports an HTTP port
    as "dashboard" whether or not it serves one (--no-dashboard keeps /health there, and
    without bokeh /status is a page asking for it), so the scheduler is asked what it
    answers at the link's path."""
    from urllib.parse import urlsplit

    try:
        link = client.dashboard_link
    except Exception:  # a scheduler that reports no HTTP service
        link = None
    if not link:
        return "dashboard: none (the scheduler serves no dashboard)"
    try:
        page = client.run_on_scheduler(dashboard_page, urlsplit(link).path or "/")
    except Exception:  # not known: the address alone
        page = "dashboard"
    if page == "none":
        return "dashboard: none (the scheduler serves no dashboard)"
    if page == "missing-bokeh":
        return (f"dashboard: {link} (a page asking for bokeh >= 3.1, which the scheduler's "
                "Python lacks: pip install bokeh)")
    return f"dashboard: {link}"


def dashboard_page(path: str, dask_scheduler=None) -> str:
    """On the scheduler: what its HTTP server answers at `path`: "dashboard",
    "missing-bokeh" (Dask's page asking for bokeh) or "none" (not found)."""
    from tornado import httputil, web

    application = getattr(dask_scheduler, "http_application", None)
    if application is None:
        return "none"
    request = httputil.HTTPServerRequest(
        start_line=httputil.RequestStartLine("GET", path, "HTTP/1.1"),
        headers=httputil.HTTPHeaders({"Host": "localhost"}))
    handler = getattr(application.find_handler(request), "handler_class", None)
    if handler is None or issubclass(handler, web.ErrorHandler):
        return "none"
    return "missing-bokeh" if handler.__name__ == "MissingBokeh" else "dashboard"


def check_scheduler(client, warn: Callable[[str], None]) -> None:
    """Say so when an existing scheduler would retry crashed runs or queue two per worker."""
    def read_config():
        import dask

        return {key: dask.config.get(key) for key in SCHEDULER_CONFIG}
    try:
        found = client.run_on_scheduler(read_config)
    except Exception:
        return
    for key, wanted in SCHEDULER_CONFIG.items():
        if float(found[key]) != wanted:
            env = "DASK_" + key.upper().replace(".", "__").replace("-", "_")
            warn(f"the scheduler has {key} = {found[key]}: a crashing run may be retried or "
                 f"blame a neighbour; start it with {env}={wanted}")


class Progress:
    """done, failed, remaining and the time left (tqdm's estimate over this session)."""

    def __init__(self, total: int, skipped: int, show: bool, label: str):
        from tqdm import tqdm

        self.label, self.total, self.done = label, total, skipped
        self.classes = {"model-failed": 0, "lost": 0, "metric-failed": 0}
        self.bar = tqdm(total=total, initial=skipped, unit="run", dynamic_ncols=True,
                        disable=not show, bar_format="{desc} {percentage:3.0f}%|{bar}| "
                                                     "[{elapsed}<{remaining} left]")
        self._show()

    def _show(self) -> None:
        classes = ", ".join(f"{k} {v}" for k, v in self.classes.items())
        self.bar.set_description_str(f"{self.label}: done {self.done} ({classes}), "
                                     f"remaining {self.total - self.done}", refresh=False)

    def advance(self, status: str) -> None:
        self.done += 1
        if status in self.classes:
            self.classes[status] += 1
        self._show()
        self.bar.update()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.bar.close()
        return False
