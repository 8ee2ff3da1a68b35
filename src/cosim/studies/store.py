"""A study's output folder:

    design.csv    every run's ID, case, values, parameters, seed: written before any run
    study.json    the study (its file's text), the FMUs' and scenario files' SHA-256,
                  the package version
    runs/ID.json  one file per finished run, written as it finishes: its row, with the hash
                  of its simulation's inputs (inputs_sha256) and of the metrics'
                  definitions (metrics_sha256), each with the package version
    runs/ID.npz   the run's recorded variables (unless the study says keep_raw = false)
    results.csv   the table of every finished run of the design so far, one row per run

Every file is written by cosim.results.write_atomic (a random temporary name in the same
folder, mode 0644, fsync, renamed over the old one, the folder fsynced), so a killed
client or a power cut leaves whole files only. An empty or broken runs/ID.json is treated
as absent: the run reruns, and the resume line says so. A run is done when its
runs/ID.json exists and its hashes are this design's: running the study again runs the
others (`plan`), and recomputes the metrics of a run whose metrics changed from its raw
results when they are kept.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from cosim.results import os_problem, write_atomic
from cosim.studies.bundle import Bundle
from cosim.studies.study import Run, Study


def write_atomically(path: Path, text: str | bytes) -> None:
    """The project's one atomic writer (cosim.results.write_atomic: mode 0644, fsync)."""
    write_atomic(path, text)


def output_problem(output: Path) -> str:
    """Why --output cannot hold a study's folder ('' if it can): the nearest existing
    folder on its path is a file, or the name is too long."""
    try:
        for folder in (output, *output.parents):
            if folder.exists():
                return "" if folder.is_dir() else \
                    f"--output {output}: {folder} is not a folder (a file is in the way)"
    except OSError as error:  # ENAMETOOLONG and the like
        return f"--output: {os_problem(error)}"
    return ""


def package_version() -> str:
    from cosim.studies.study import package_version as version

    return version()


@dataclass
class Plan:
    """What resuming a study folder finds, run by run."""

    done: dict[str, dict] = field(default_factory=dict)  # ID -> row, up to date
    todo: list[Run] = field(default_factory=list)  # to run (missing, stale, lost)
    recompute: list[Run] = field(default_factory=list)  # metrics again, from raw results
    stale: int = 0  # stored, but from other inputs or metrics, and no raw results: rerun
    unreadable: int = 0  # an empty or broken runs/ID.json: treated as absent
    lost: int = 0  # lost last time (a dead worker, a lost connection): retried

    def line(self) -> str:
        return (f"resume: {len(self.done)} up to date, {len(self.recompute)} recomputed from "
                f"stored raw results (metrics changed or failed), {self.stale} stale rerun "
                f"(inputs, package version or metrics changed), {self.lost} lost retried, "
                f"{self.unreadable} unreadable run files rerun")


def cell(value) -> str:
    if isinstance(value, float):
        return repr(value)  # round-trips exactly: tables compare bit for bit
    return "" if value is None else str(value)


def parse_cell(text: str):
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def to_csv(header: list[str], rows: list[dict]) -> str:
    buffer = io.StringIO()
    writer = csv.writer(buffer)
    writer.writerow(header)
    for row in rows:
        writer.writerow([cell(row.get(name)) for name in header])
    return buffer.getvalue()


def read_table(path: Path) -> list[dict]:
    with Path(path).open(newline="") as f:
        return [{k: parse_cell(v) for k, v in row.items()} for row in csv.DictReader(f)]


class StudyFolder:
    def __init__(self, out: Path, study: Study, bundle: Bundle, runs: list[Run]):
        self.out, self.study, self.bundle, self.runs = Path(out), study, bundle, runs
        self.runs_dir = self.out / "runs"
        self.value_names = list(dict.fromkeys(k for r in runs for k in r.values
                                              if k in study.parameters))
        self.parameter_names = list(dict.fromkeys(k for r in runs
                                                  for k in r.flat_parameters()))
        self.metric_names = [c for m in study.metrics for c in m.columns()]

    @property
    def table_path(self) -> Path:
        return self.out / "results.csv"

    def prepare(self) -> None:
        """design.csv and study.json, before any run starts."""
        header = ["id", "index", "case", *self.value_names, *self.parameter_names,
                  "seed_index", "stop_time"]
        write_atomically(self.out / "design.csv", to_csv(header, [self.design_row(r)
                                                                  for r in self.runs]))
        info = {"study": self.study.name, "description": self.study.description,
                "plot": self.study.plot, "plot_settings": self.study.settings,
                "study_file": str(self.study.path),
                "study_text": self.study.text, "runs": len(self.runs),
                "fmus_sha256": self.bundle.all_fmu_hashes(self.study.path.parent),
                "scenario_files_sha256": {n: self.bundle.scenario_hash(n)
                                          for n in self.bundle.scenario_files},
                "package_version": package_version(),
                "metrics": {m.name: m.unit for m in self.study.metrics},
                "written": datetime.now(UTC).isoformat(timespec="seconds")}
        write_atomically(self.out / "study.json", json.dumps(info, indent=1))

    def design_row(self, run: Run) -> dict:
        return {"id": run.id, "index": run.index, "case": run.case,
                "seed_index": run.seed_index, "stop_time": run.stop_time} | {
            k: run.values[k] for k in self.value_names if k in run.values
        } | run.flat_parameters()

    def done(self) -> dict[str, dict]:
        """Finished, up-to-date runs of this design, by ID."""
        return self.plan(self.study.metrics_hash()).done

    def stored(self, run: Run) -> dict | None:
        """runs/ID.json, or None if absent; {} if it is empty or not whole JSON."""
        path = self.runs_dir / f"{run.id}.json"
        try:
            text = path.read_text()
        except FileNotFoundError:
            return None
        try:
            row = json.loads(text)
        except (json.JSONDecodeError, UnicodeDecodeError):
            return {}
        return row if isinstance(row, dict) and row.get("id") == run.id else {}

    def raw_path(self, run: Run) -> Path:
        return self.runs_dir / f"{run.id}.npz"

    def plan(self, metrics_hash: str) -> Plan:
        """Which stored runs are up to date, which need their metrics again and which must
        run (again). A row is reused only if its simulation's inputs (scenario, FMUs,
        parameters, package version) and its metrics' definitions are this design's."""
        plan = Plan()
        for run in self.runs:
            row = self.stored(run)
            if row is None:
                plan.todo.append(run)
            elif not row:
                plan.unreadable += 1
                plan.todo.append(run)
            elif row.get("inputs_sha256") != run.inputs_hash:
                plan.stale += 1
                plan.todo.append(run)
            elif row.get("status") == "lost":
                plan.lost += 1
                plan.todo.append(run)
            elif row.get("status") in ("failed", "model-failed"):
                plan.done[run.id] = row  # final: the same inputs fail the same way
            elif (row.get("metrics_sha256") == metrics_hash
                  and row.get("status") != "metric-failed"):
                plan.done[run.id] = row
            elif self.raw_path(run).is_file():
                plan.recompute.append(run)
                plan.done[run.id] = row  # until recomputed: its simulation is kept
            else:
                plan.stale += 1
                plan.todo.append(run)
        return plan

    def read_raw(self, run: Run) -> dict[str, np.ndarray]:
        with np.load(self.raw_path(run)) as data:
            return {k: data[k] for k in data.files}

    def record(self, row: dict) -> None:
        """runs/ID.npz (the raw results, if the row brings them), then runs/ID.json: a run
        whose .json exists has its .npz complete."""
        row = dict(row)
        raw = row.pop("raw", None)
        if raw is not None:
            buffer = io.BytesIO()
            np.savez_compressed(buffer, **raw)
            write_atomically(self.runs_dir / f"{row['id']}.npz", buffer.getvalue())
        write_atomically(self.runs_dir / f"{row['id']}.json", json.dumps(row))

    def relocate(self, why: OSError, done: dict[str, dict]) -> Path:
        """The output folder cannot be written any more (removed, replaced by a file, made
        unwritable during the study): go on in a new folder in $TMPDIR, with this study's
        design.csv, study.json and every finished run (their raw results copied where the
        old folder can still be read), and return it. An OSError if that fails too."""
        import shutil
        import tempfile

        old_runs = self.runs_dir
        self.out = Path(tempfile.mkdtemp(prefix=f"cosim-study-{self.study.name[:60]}-"))
        self.runs_dir = self.out / "runs"
        self.runs_dir.mkdir()
        self.prepare()
        for run_id, row in done.items():
            raw = old_runs / f"{run_id}.npz"
            with contextlib.suppress(OSError):  # unreadable: the row is kept, its raw not
                shutil.copyfile(raw, self.runs_dir / raw.name)
            self.record(row)
        self.write_table(done)
        self.moved_because = why
        return self.out

    def write_table(self, done: dict[str, dict]) -> Path:
        header = ["id", "index", "case", *self.value_names, *self.parameter_names,
                  "seed_index", "stop_time", "status", "message", *self.metric_names,
                  "wall_time_s", "started_unix", "worker"]
        rows = []
        for run in self.runs:
            row = done.get(run.id)
            if row is None:
                continue
            metrics = {k: row["metrics"].get(k, math.nan) for k in self.metric_names}
            rows.append(self.design_row(run) | metrics | {k: row.get(k) for k in (
                "status", "message", "wall_time_s", "started_unix", "worker")})
        write_atomically(self.table_path, to_csv(header, rows))
        return self.table_path
