"""One run of a study, where it runs (a Dask worker, or this process): the scenario from
the worker's own copy of the bundle, through the runner, reduced to its metrics.

Statuses (the failure classes):
- "ok";
- "model-failed": an FMU error (fmi2Error: a bad value, diverged motion) or a scenario
  error: the run's result, with the message, not an exception: it is data, final, and
  running it again would fail the same way;
- "metric-failed": the simulation ran, a metric could not be computed (named in the
  message, NaN in the table): the raw results are kept, so that resume recomputes it;
- "lost": the run did not come back (its worker died, the connection was lost, the task
  was cancelled): made by the client (dask_run.py), retried on resume.
"""

from __future__ import annotations

import math
import os
import socket
import time
from pathlib import Path

import numpy as np
from distributed.diagnostics.plugin import WorkerPlugin

from cosim.studies.bundle import Bundle
from cosim.studies.metrics import Metric, evaluate_each
from cosim.studies.study import Run

EXTRACTED: dict[str, Path] = {}  # bundle digest -> this process's copy


class BundlePlugin(WorkerPlugin):
    """Ships the bundle's bytes to each worker once (workers that join or restart later
    too) and writes them into the worker's local directory."""

    def __init__(self, bundle: Bundle):
        self.bundle = bundle
        self.name = f"cosim-bundle-{bundle.digest}"

    def setup(self, worker) -> None:
        EXTRACTED[self.bundle.digest] = self.bundle.extract(Path(worker.local_directory))
        import cosim.scenarios.runner  # noqa: F401 - warm: the first run pays no imports


def where_am_i() -> str:
    try:
        from distributed import get_worker

        return str(get_worker().name)
    except ValueError:  # not in a worker
        return f"{socket.gethostname()}:{os.getpid()}"


def run_on_worker(digest: str, run: Run, metrics: list[Metric], metrics_hash: str = "",
                  keep_raw: bool = True) -> dict:
    """The task a worker runs: its copy of the bundle must be there (BundlePlugin)."""
    folder = EXTRACTED.get(digest)
    if folder is None:
        return failed_row(run, "the scenario files did not reach this worker", 0.0,
                          time.time())
    return run_in(folder, run, metrics, metrics_hash, keep_raw)


def run_in(folder: Path, run: Run, metrics: list[Metric], metrics_hash: str = "",
           keep_raw: bool = True) -> dict:
    """Run `run` from the bundle extracted in `folder`; one row of the results, with the
    recorded variables under "raw" when they are to be kept."""
    from cosim.scenarios import runner

    started, started_unix = time.perf_counter(), time.time()
    try:
        columns, _ = runner.run(folder / run.scenario, run.stop_time, run.overrides)
    except Exception as error:
        return failed_row(run, f"{type(error).__name__}: {error}",
                          time.perf_counter() - started, started_unix)
    row = base_row(run, "ok", "", time.perf_counter() - started, started_unix)
    row |= measure(run, metrics, columns, metrics_hash) | {"ran_from": str(folder)}
    if keep_raw or row["status"] == "metric-failed":  # a failed metric is recomputed
        row["raw"] = {k: np.asarray(v) for k, v in columns.items()}
    return row


def measure(run: Run, metrics: list[Metric], columns: dict, metrics_hash: str) -> dict:
    """The metrics of one run's recorded variables: on the worker after the run, or on the
    client from the stored raw results when the metrics changed."""
    values = run.values | {"stop_time": run.stop_time}
    measured, failures = evaluate_each(metrics, columns, values)
    return {"metrics": {k: (float(v) if v is not None else math.nan)
                        for k, v in measured.items()},
            "metrics_sha256": metrics_hash,
            "status": "metric-failed" if failures else "ok",
            "message": "; ".join(f"metric {k}: {v}" for k, v in failures.items())}


def base_row(run: Run, status: str, message: str, wall: float,
             started_unix: float = math.nan) -> dict:
    return {"id": run.id, "index": run.index, "case": run.case, "status": status,
            "inputs_sha256": run.inputs_hash,
            "message": message, "wall_time_s": round(wall, 4), "started_unix": started_unix,
            "worker": where_am_i()}


def failed_row(run: Run, message: str, wall: float, started_unix: float = math.nan) -> dict:
    return base_row(run, "model-failed", message, wall, started_unix) | {"metrics": {}}


def lost_row(run: Run, message: str, worker: str | None) -> dict:
    """A run that did not come back: the worker it was on, where the scheduler said."""
    return base_row(run, "lost", message, math.nan) | {"metrics": {}, "worker": worker or ""}
