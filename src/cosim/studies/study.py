"""A study file (TOML) and the design it describes: every run's parameters and seeds.

A study names one scenario (or several `[[cases]]`, each with its scenario and constants),
a stop time, fixed `instance.param` overrides, the varied parameters and the metrics:

    [study]      name, description, scenario (relative to the file), stop_time (a number or
                 an expression of the run's values), plot (which picture fits)
    [fixed]      "instance.param" = value, for every run
    [design]     type = "grid" (every combination), "list" (rows), "lhs" or "sobol"
                 (scipy.stats.qmc, with samples and seed); [design.parameters] gives each
                 varied name: values = [...], or from/to/count (grid), or low/high
                 (uniform) or mean/std (normal) for a sampled design
    [derived]    "instance.param" = "expression of the varied names and the case's values"
    [replicates] count, seed, seed_parameters: each run's seeds come from
                 numpy.random.SeedSequence(seed).spawn(runs), one integer per seed parameter
                 (31 bits of generate_state: an FMI Integer is signed 32-bit)
    [[metrics]]  name, kind, variable, unit, ... (metrics.py)

A name with a dot is an FMU parameter; a name without one is a study value, usable in the
expressions. `extends = "other.toml"` starts from another study file and overrides tables
of it key by key (a shortened version of a study, say).

Each run's ID is a stable hash of the scenario files, the FMUs (by their path relative to
the study file, and their SHA-256), the run's parameters, stop time, seed index and
replicate index, so a study run again into the same folder can tell what is missing. Two
runs with one ID are refused. Each run also carries `inputs_hash`, the ID's inputs and the
package version (cosim.__version__): what its simulation came from, checked on resume.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cosim.errors import CosimError
from cosim.studies import expressions, schema
from cosim.studies.bundle import Bundle
from cosim.studies.metrics import Metric, metric_from_table

DESIGN_TYPES = ("grid", "list", "lhs", "sobol")
MAX_RUNS = 1_000_000  # a design larger than this is refused, with its size
RESULT_COLUMNS = ("id", "index", "case", "seed_index", "stop_time", "status", "message",
                  "wall_time_s", "started_unix", "worker")  # results.csv's own


class StudyError(CosimError, ValueError):
    """The study file is not usable: says every problem found, at once."""


@dataclass(frozen=True)
class Run:
    """One run of the design: what the worker needs, nothing else."""

    id: str
    index: int
    case: str
    scenario: str  # the .ssd, relative to the bundle's root
    stop_time: float
    overrides: dict[str, dict[str, float]]  # instance -> parameter -> value
    values: dict[str, float]  # the varied study values and the case's constants
    seed_index: int | None  # which child of the study's SeedSequence
    replicate: int = 0  # which replicate of its design point
    inputs_hash: str = ""  # the simulation's inputs and the package version (resume)

    def flat_parameters(self) -> dict[str, float]:
        return {f"{inst}.{name}": value for inst, params in self.overrides.items()
                for name, value in params.items()}


@dataclass
class Case:
    name: str
    scenario: Path
    values: dict[str, float] = field(default_factory=dict)
    fixed: dict[str, float] = field(default_factory=dict)


@dataclass
class Study:
    name: str
    path: Path
    text: str  # the study file (and what it extends), as read: for the metadata
    description: str
    plot: str
    cases: list[Case]
    stop_time: str  # an expression (a number is one)
    fixed: dict[str, float]
    design_type: str
    parameters: dict[str, dict]
    derived: dict[str, str]
    samples: int | None
    design_seed: int | None
    replicates: int
    seed: int | None
    seed_parameters: list[str]
    metrics: list[Metric]
    settings: dict = field(default_factory=dict)  # [plot] and other free tables
    keep_raw: bool = True  # store each run's recorded variables (runs/ID.npz)

    def bundle(self) -> Bundle:
        return Bundle.from_scenarios([c.scenario for c in self.cases])

    def design(self, bundle: Bundle | None = None) -> list[Run]:
        """Every run, in a fixed order: case, design point, replicate."""
        bundle = bundle or self.bundle()
        points = self.design_points()
        n_seeded = len(self.cases) * len(points) * self.replicates
        children = (np.random.SeedSequence(self.seed).spawn(n_seeded)
                    if self.seed_parameters else [])
        runs = []
        for case, point, replicate in itertools.product(self.cases, points,
                                                       range(self.replicates)):
            index = len(runs)
            values = case.values | {k: v for k, v in point.items() if "." not in k}
            flat = dict(self.fixed) | dict(case.fixed)
            flat |= {k: v for k, v in point.items() if "." in k}
            for name, text in self.derived.items():
                flat[name] = expressions.evaluate(text, values | flat)
            seed_index = None
            if children:
                seed_index = index
                seeds = run_seeds(children[index], len(self.seed_parameters))
                flat |= dict(zip(self.seed_parameters, seeds, strict=True))
            stop = expressions.evaluate(self.stop_time, values | flat)
            overrides: dict[str, dict[str, float]] = {}
            for name, value in flat.items():
                instance, _, param = name.partition(".")
                overrides.setdefault(instance, {})[param] = value
            scenario = bundle.relative(case.scenario)
            payload = run_payload(bundle, scenario, overrides, stop, seed_index, replicate,
                                  self.path.parent)
            runs.append(Run(digest(payload)[:16], index, case.name, scenario, stop, overrides,
                            values, seed_index, replicate,
                            digest(payload | {"package_version": package_version()})))
        first: dict[str, Run] = {}
        for run in runs:
            if run.id in first:
                raise StudyError(f"runs {first[run.id].index} and {run.index} are the same run "
                                 f"(case {run.case}, {run.flat_parameters()}): one run ID "
                                 "for two rows")
            first[run.id] = run
        return runs

    def metrics_hash(self) -> str:
        """The metrics' definitions and the package version: what turned raw results into
        a row's metrics."""
        return digest({"metrics": [dataclasses.asdict(m) for m in self.metrics],
                       "package_version": package_version()})

    def design_points(self) -> list[dict[str, float]]:
        names = list(self.parameters)
        if self.design_type == "grid":
            axes = [grid_values(self.parameters[n]) for n in names]
            return [dict(zip(names, combo, strict=True)) for combo in itertools.product(*axes)]
        if self.design_type == "list":
            columns = [self.parameters[n]["values"] for n in names]
            return [dict(zip(names, row, strict=True)) for row in zip(*columns, strict=True)]
        from scipy.stats import norm, qmc

        if not names:
            return [{} for _ in range(self.samples)]
        engine = (qmc.LatinHypercube(d=len(names), seed=self.design_seed)
                  if self.design_type == "lhs"
                  else qmc.Sobol(d=len(names), scramble=True, seed=self.design_seed))
        unit = engine.random(self.samples)
        points = []
        for row in unit:
            point = {}
            for name, u in zip(names, row, strict=True):
                spec = self.parameters[name]
                if "mean" in spec:
                    point[name] = float(number(spec["mean"])
                                        + number(spec["std"]) * norm.ppf(u))
                else:
                    low, high = number(spec["low"]), number(spec["high"])
                    point[name] = float(low + (high - low) * u)
            points.append(point)
        return points


def run_seeds(child: np.random.SeedSequence, count: int) -> list[int]:
    """`count` integers from one run's SeedSequence, in [0, 2^31): an FMI Integer is a
    signed 32-bit value, and a uint32 above 2^31 - 1 would arrive negative."""
    return [int(s) & 0x7FFFFFFF for s in child.generate_state(count, np.uint32)]


def number(value) -> float:
    """A number in a study file: a TOML number or an expression without names."""
    return expressions.evaluate(value, {}) if isinstance(value, str) else float(value)


def grid_values(spec: dict) -> list[float]:
    if "values" in spec:
        return [v if isinstance(v, int) else number(v) for v in spec["values"]]
    start, stop, count = number(spec["from"]), number(spec["to"]), int(spec["count"])
    # rounded so that 0.6 + k * 0.01 is the 0.61 a reader expects, in IDs and tables
    return [round(float(v), 12) for v in np.linspace(start, stop, count)]


def package_version() -> str:
    import cosim

    return cosim.__version__


def digest(payload: dict) -> str:
    """Stable across processes and machines: JSON of sorted keys, floats by repr."""
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()


def run_payload(bundle: Bundle, scenario: str, overrides: dict, stop_time: float,
                seed_index: int | None, replicate: int, base: Path) -> dict:
    return {"scenario": bundle.scenario_hash(scenario),
            "fmus": bundle.fmu_hashes(scenario, base), "overrides": overrides,
            "stop_time": stop_time, "seed": seed_index, "replicate": replicate}


def merged(base: dict, override: dict) -> dict:
    out = dict(base)
    for key, value in override.items():
        out[key] = merged(out[key], value) if isinstance(value, dict) and isinstance(
            out.get(key), dict) else value
    return out


def read_table(path: Path, seen: tuple[Path, ...] = ()) -> tuple[dict, str]:
    if not path.is_file():
        raise StudyError(f"study file not found: {path}")
    if path.resolve() in seen:
        raise StudyError(f"{path.name}: extends itself")
    try:
        text = path.read_bytes().decode("utf-8")
    except UnicodeDecodeError as error:
        raise StudyError(f"{path.name}: not UTF-8 text (byte {error.start})") from None
    try:
        table = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise StudyError(f"{path.name}: not valid TOML ({error})") from None
    if shape := schema.problems(table):
        raise StudyError(f"{path.name}: " + "; ".join(shape))
    parent = table.pop("extends", None)
    if parent is None:
        return table, text
    base, base_text = read_table(path.parent / parent, (*seen, path.resolve()))
    # relative paths in the base stay relative to the base's folder: made absolute here
    base_folder = (path.parent / parent).resolve().parent
    for table_ in [base.get("study", {}), *base.get("cases", [])]:
        if "scenario" in table_:
            table_["scenario"] = str(base_folder / table_["scenario"])
    combined = merged(base, table)
    # a varied parameter given again is given whole (values replace from/to/count)
    for name, spec in table.get("design", {}).get("parameters", {}).items():
        combined["design"]["parameters"][name] = spec
    return combined, base_text + "\n# ---- extended by " + path.name + "\n" + text


def read_study(path: str | Path) -> Study:
    """Read and check a study file; every problem in one StudyError."""
    path = Path(path)
    table, text = read_table(path)
    return study_from_table(table, path, text)


def study_from_table(table: dict, path: Path, text: str | None = None) -> Study:
    """A study from its file's tables (as tomllib reads them): `path` names the study
    (its stem, the default name) and its folder is where scenarios are found from and
    run IDs are made relative to; `text` is kept in the metadata (default the tables as
    JSON). Every problem in one StudyError."""
    path = Path(path)
    if text is None:  # given as Python objects, not read from a file
        if "extends" in table:
            raise StudyError(f"{path.name}: 'extends' needs a study file (read_study)")
        if shape := schema.problems(table):
            raise StudyError(f"{path.name}: " + "; ".join(shape))
        text = json.dumps(table, indent=1, default=str)
    problems: list[str] = []
    head = table.get("study", {})
    name = head.get("name", path.stem)
    design = table.get("design", {})
    design_type = design.get("type", "grid")
    if design_type not in DESIGN_TYPES:
        problems.append(f"design type '{design_type}' (one of {', '.join(DESIGN_TYPES)})")
    parameters = design.get("parameters", {})
    for pname, spec in parameters.items():
        problems += parameter_problems(pname, spec, design_type)
    samples = design.get("samples")
    if design_type in ("lhs", "sobol") and not (isinstance(samples, int) and samples > 0):
        problems.append(f"design type {design_type} needs samples = a positive integer")
    cases = read_cases(path, head, table.get("cases"), problems)
    replicates = table.get("replicates", {})
    count = replicates.get("count", 1)
    if not (isinstance(count, int) and count >= 1):
        problems.append(f"replicates count = {count} must be a positive integer")
    seed_parameters = list(replicates.get("seed_parameters", []))
    if seed_parameters and not isinstance(replicates.get("seed"), int):
        problems.append("replicates: seed_parameters need an integer study seed")
    stop_time = str(head.get("stop_time", ""))
    if not stop_time:
        problems.append("study: no stop_time")
    metrics = []
    for i, spec in enumerate(table.get("metrics", [])):
        try:
            metrics.append(metric_from_table(spec))
        except ValueError as error:
            problems.append(f"metric {spec.get('name', i + 1)}: {error}")
    if not metrics:
        problems.append("no [[metrics]]: a run would measure nothing")
    names = [m.name for m in metrics]
    if len(set(names)) != len(names):
        problems.append(f"metric names repeat: {names}")
    taken = set(RESULT_COLUMNS) | set(parameters)
    for column in [c for m in metrics for c in m.columns()]:
        if column in taken:
            problems.append(f"metric name '{column}' collides with results.csv's own column "
                            f"'{column}'")
    for key in [*table.get("fixed", {}), *table.get("derived", {}), *seed_parameters]:
        if "." not in key:
            problems.append(f"'{key}' is not instance.param")
    for key, text_value in table.get("derived", {}).items():
        try:
            expressions.parse(str(text_value))
        except expressions.ExpressionError as error:
            problems.append(f"derived {key}: {error}")
    problems += front_door_problems(table, metrics, cases, design_type, parameters, samples,
                                    count)
    if problems:
        raise StudyError(f"{path.name}: " + "; ".join(problems))
    study = Study(name=name, path=path, text=text, description=head.get("description", ""),
                  plot=head.get("plot", ""), cases=cases, stop_time=stop_time,
                  fixed=dict(table.get("fixed", {})), design_type=design_type,
                  parameters=parameters, derived=dict(table.get("derived", {})),
                  samples=samples, design_seed=design.get("seed"), replicates=count,
                  seed=replicates.get("seed"), seed_parameters=seed_parameters,
                  metrics=metrics, settings=table.get("plot", {}),
                  keep_raw=head.get("keep_raw", True))
    try:  # every expression evaluates on the first run of each case
        runs = study.design()
        for run in runs:
            if not (math.isfinite(run.stop_time) and run.stop_time > 0):
                raise StudyError(f"study.stop_time: {run.stop_time:g} for run {run.index} "
                                 "(a finite time > 0 s)")
        for case in study.cases:  # factors and windows, on each case's first run
            first = next(r for r in runs if r.case == case.name)
            values = first.values | {"stop_time": first.stop_time}
            for metric in metrics:
                for what, text_ in [("factor", metric.factor),
                                    *(("window", w) for w in metric.window or ())]:
                    try:
                        expressions.evaluate(text_, values)
                    except expressions.ExpressionError as error:
                        raise StudyError(f"metric {metric.name} {what}: {error}") from None
    except (expressions.ExpressionError, ValueError, KeyError) as error:
        message = str(error)
        if isinstance(error, expressions.ExpressionError) and "stop_time" not in message:
            message = f"an expression (stop_time, derived or a bound): {message}"
        raise StudyError(f"{path.name}: {message}") from None
    return study


def design_size(design_type: str, parameters: dict, samples, cases: int, replicates: int
                ) -> int:
    """How many runs the design makes, computed without making them."""
    if design_type == "grid":
        points = 1
        for spec in parameters.values():
            points *= len(spec["values"]) if "values" in spec else int(spec.get("count", 1))
    elif design_type == "list":
        points = max((len(spec.get("values", [])) for spec in parameters.values()),
                     default=1)
    else:
        points = int(samples or 1)
    return points * cases * replicates


def front_door_problems(table: dict, metrics, cases, design_type, parameters, samples,
                        count) -> list[str]:
    """What the schema cannot say: the design's size, repeated case names, the plot's
    metrics, the name's folder."""
    problems = []
    if design_type in DESIGN_TYPES and all(isinstance(s, dict) for s in parameters.values()):
        size = design_size(design_type, parameters, samples, len(cases), int(count))
        if size > MAX_RUNS:
            problems.append(f"the design has {size:.3g} runs (at most {MAX_RUNS:,}: "
                            "samples, replicates count, grid counts)")
    names = [c.name for c in cases]
    for name in sorted({n for n in names if names.count(n) > 1}):
        problems.append(f"cases: case name '{name}' given twice")
    columns = {c for m in metrics for c in m.columns()}
    for name in table.get("plot", {}).get("metrics", []):
        if columns and name not in columns:
            problems.append(f"plot.metrics: '{name}' is not a metric "
                            f"({', '.join(sorted(columns))})")
    return problems


def parameter_problems(name: str, spec, design_type: str) -> list[str]:
    if not isinstance(spec, dict):
        return [f"parameter {name}: a table is expected (values = [...], from/to/count, ...)"]
    keys = set(spec)
    if design_type == "grid":
        ok = keys == {"values"} or keys == {"from", "to", "count"}
        return [] if ok else [f"parameter {name}: give values = [...] or from, to, count"]
    if design_type == "list":
        return [] if keys == {"values"} else [f"parameter {name}: give values = [...]"]
    if keys in ({"low", "high"}, {"mean", "std"}):
        return []
    return [f"parameter {name}: give low, high (uniform) or mean, std (normal)"]


def read_cases(path: Path, head: dict, tables: list | None, problems: list[str]) -> list[Case]:
    tables = tables or [{"name": head.get("name", path.stem),
                         "scenario": head.get("scenario", "")}]
    cases = []
    for table in tables:
        scenario = (path.parent / str(table.get("scenario", ""))).resolve()
        if not table.get("scenario") or not scenario.is_file():
            problems.append(f"scenario not found: {table.get('scenario') or '(none named)'}"
                            f" (case {table.get('name', '?')})")
        values = {k: number(v) for k, v in table.get("values", {}).items()}
        cases.append(Case(str(table.get("name", scenario.stem)), scenario, values,
                          dict(table.get("fixed", {}))))
    return cases
