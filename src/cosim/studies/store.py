"""A study's output folder:

    design.csv    every run's ID, case, values, parameters, seed: written before any run
    study.json    the study (its file's text), the FMUs' and scenario files' SHA-256,
                  the package version
    runs/ID.json  one file per finished run, written as it finishes
    results.csv   the table of every finished run of the design so far, one row per run

Every file is written to a temporary name in the same folder and renamed over the old one
(os.replace is atomic), so a killed client leaves whole files only. A run is done when its
runs/ID.json exists: running the study again runs the others.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import tempfile
from datetime import UTC, datetime
from importlib import metadata
from pathlib import Path

from cosim.studies.bundle import Bundle
from cosim.studies.study import Run, Study


def write_atomically(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "w", newline="") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def package_version() -> str:
    try:
        return metadata.version("cosim")
    except metadata.PackageNotFoundError:
        return "unknown"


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
                "fmus_sha256": self.bundle.all_fmu_hashes(),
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
        """Finished runs of this design, by ID (files of other designs are ignored)."""
        wanted = {r.id for r in self.runs}
        out = {}
        if self.runs_dir.is_dir():
            for path in self.runs_dir.glob("*.json"):
                if path.stem in wanted:
                    out[path.stem] = json.loads(path.read_text())
        return out

    def record(self, row: dict) -> None:
        write_atomically(self.runs_dir / f"{row['id']}.json", json.dumps(row))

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
