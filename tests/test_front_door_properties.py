"""Property-based tests of the front door (hypothesis): mutated committed scenarios and
random `--set` values through `cosim run`, in this process.

The property: exit 0 with a result that honours the input (the recorded columns are the
scenario's outputs, the run reached the stop time); exit 2 with one line naming the
problem, and then `cosim validate` does not call the file valid (unless the run's short
--stop-time was the reason); or exit 3, an FMU failed during the run, with the CSV
marked `failed`. Never a traceback, never another status. The tallies are printed at
the end (pytest -s)."""

from __future__ import annotations

import contextlib
import copy
import decimal
import io
import shutil
from collections import Counter
from pathlib import Path

import pytest
from conftest import ORCHESTRATION, scenario_text
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from lxml import etree

from cosim import cli, results
from cosim.scenarios import runner
from cosim.ssp import FMI2_INTEGER_RANGE, ScenarioError, read_ssd

TALLY: Counter = Counter()
EXTREMES = ["0", "-0", "-1", "1", "2.5", "1e308", "-1e308", "1e-300", "nan", "inf", "-inf",
            "2147483648", "-2147483649", "", "abc", "true", "0.5", "30.0", "1e30"]
TAGS = ["{http://ssp-standard.org/SSP1/SystemStructureParameterValues}Real",
        "{http://ssp-standard.org/SSP1/SystemStructureParameterValues}Integer",
        "{http://ssp-standard.org/SSP1/SystemStructureParameterValues}Boolean",
        "{http://ssp-standard.org/SSP1/SystemStructureDescription}Component",
        "{http://ssp-standard.org/SSP1/SystemStructureDescription}Connection"]
PROPERTY = settings(max_examples=40, deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.too_slow,
                                           HealthCheck.function_scoped_fixture])


def main(*argv) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            status = cli.main([str(a) for a in argv])
        except BaseException as error:  # the property: never; recorded as the failure
            return -1, out.getvalue(), f"{type(error).__name__}: {error}"
    return status, out.getvalue(), err.getvalue()


def copy_scenario(name: str, target: Path) -> Path:
    if target.exists():
        shutil.rmtree(target)
    (target / name).mkdir(parents=True)
    for ssv in (ORCHESTRATION / name).glob("*.ssv"):
        shutil.copy(ssv, target / name / ssv.name)
    text = scenario_text(name)
    (target / f"{name}.ssd").write_text(text)
    return target / f"{name}.ssd"


def mutate(data, path: Path) -> str:
    """One mutation of the XML file at `path`, drawn by hypothesis; says what it did."""
    tree = etree.parse(str(path))
    nodes = [n for n in tree.getroot().iter() if isinstance(n.tag, str)]
    node = data.draw(st.sampled_from(nodes))
    applicable = ["retype"]
    if node.getparent() is not None:
        applicable += ["drop", "duplicate"]
    if node.attrib:
        applicable += ["drop attribute", "set attribute", "set attribute"]
    operation = data.draw(st.sampled_from(applicable))
    local = etree.QName(node).localname
    if operation == "drop":
        node.getparent().remove(node)
    elif operation == "duplicate":
        node.addnext(copy.deepcopy(node))
    elif operation in ("drop attribute", "set attribute"):
        attribute = data.draw(st.sampled_from(sorted(node.attrib)))
        if operation == "drop attribute":
            del node.attrib[attribute]
        else:
            node.set(attribute, data.draw(st.sampled_from(EXTREMES)))
        local += f"@{attribute}"
    else:
        node.tag = data.draw(st.sampled_from(TAGS))
    tree.write(str(path), xml_declaration=True, encoding="UTF-8")
    return f"{operation} {local}"


def check_outcome(status: int, out: str, err: str, csv_file: Path, ssd: Path | None,
                  stop: float) -> str:
    assert status in (0, 2, 3), err
    assert "Traceback" not in err
    if status == 2:
        assert len(err.strip().splitlines()) == 1 and err.startswith("cosim: "), err
        return "refused (exit 2)"
    columns, metadata = results.read_csv(csv_file)
    if status == 3:
        assert metadata["failed"] and metadata["failed"]["message"], metadata
        return "FMU failed during the run (exit 3)"
    assert err.strip() == "" or "real time" in err, err
    assert metadata["failed"] is False and metadata["interrupted"] is False
    assert columns["time"][-1] == pytest.approx(stop)
    if ssd is not None:  # the recorded columns are the (mutated) scenario's outputs
        scenario = read_ssd(ssd)
        assert list(columns) == ["time", *(f"{e}.{v}" for e, v in scenario.outputs)]
    return "ran (exit 0)"


@pytest.mark.parametrize(("name", "stop"), [("pointing", 0.2), ("deployment", 2.0),
                                            ("mission", 0.2)])
def test_mutated_scenarios_run_or_are_refused_in_one_line(tmp_path, name, stop):
    examples = {"pointing": 40, "deployment": 40, "mission": 10}[name]

    @settings(PROPERTY, max_examples=examples)
    @given(data=st.data())
    def run(data):
        ssd = copy_scenario(name, tmp_path / "case")
        files = [ssd, *sorted((ssd.parent / name).glob("*.ssv"))]
        target = data.draw(st.sampled_from(files))
        what = mutate(data, target)
        out_dir = tmp_path / "out"
        shutil.rmtree(out_dir, ignore_errors=True)
        status, out, err = main("run", ssd, "--stop-time", stop, "--output", out_dir)
        outcome = check_outcome(status, out, err, out_dir / f"{read_name(ssd)}.csv",
                                ssd if status == 0 else None, stop)
        TALLY[f"scenario mutation, {outcome}"] += 1
        TALLY[f"scenario mutation ({target.suffix}), {what.rsplit(' ', 1)[0]}"] += 1
        if status == 2:  # validate must not call it valid, unless --stop-time was why
            verdict, _, trouble = main("validate", ssd)
            assert verdict in (0, 1) and "Traceback" not in trouble, trouble
            if verdict == 0:
                assert "divide the run" in err or "stop time" in err, err
            TALLY["refused mutation, validate " + ("says not valid" if verdict else
                                                   "valid (the run's --stop-time)")] += 1
    run()


def read_name(ssd: Path) -> str:
    try:
        return read_ssd(ssd).name
    except ScenarioError:
        return "none"


def exact(kind: str, text: str) -> decimal.Decimal | bool | None:
    """What the text means exactly for an FMI type, decided independently of the code
    under test (decimal arithmetic); None if it has no exact value of that type."""
    text = text.strip()
    if kind == "Boolean":
        return {"true": True, "1": True, "false": False, "0": False}.get(text)
    try:
        value = decimal.Decimal(text)
    except decimal.InvalidOperation:
        return None
    if not value.is_finite():
        return None
    if kind == "Integer":
        low, high = FMI2_INTEGER_RANGE
        return value if value == value.to_integral_value() and low <= value <= high else None
    return value


NUMBER_TEXT = st.one_of(
    st.integers(min_value=-2**40, max_value=2**40).map(str),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.floats(min_value=-1e3, max_value=1e3).map(lambda x: f"{x:.3f}"),
    st.sampled_from([*EXTREMES, "1.0", "3.", " 4 ", "1_000", "0x10", "1e3", "8.000001"]))


@settings(PROPERTY, max_examples=60)
@given(parameter=st.sampled_from([("mode", "Integer"), ("n_segments", "Integer"),
                                  ("alpha", "Real"), ("initial_length", "Real")]),
       text=NUMBER_TEXT)
def test_set_values_reach_the_fmu_exactly_or_are_refused(parameter, text):
    """--set NAME=TEXT on the deployment: the FMU then holds exactly the value the text
    means for the variable's type, or the input is refused in one line."""
    name, kind = parameter
    meaning = exact(kind, text)
    try:
        _, system, _, _ = runner.prepare(ORCHESTRATION / "deployment.ssd", 1.0,
                                         {"tether": {name: text}})
    except ScenarioError as error:
        assert "\n" not in str(error)
        outcome = ("refused, no exact value" if meaning is None else
                   "refused by the FMU (its range)")
        if meaning is not None:  # a value of the right type: only the FMU may refuse it
            assert "tether" in str(error), str(error)
        TALLY[f"--set {kind}, {outcome}"] += 1
        return
    try:
        held = system.instances["tether"].get([name])[0]
    finally:
        system.free()
    assert meaning is not None, f"{text!r} accepted for an {kind}"
    assert decimal.Decimal(held) == (meaning if kind == "Integer" else
                                     decimal.Decimal(float(meaning)))
    TALLY[f"--set {kind}, accepted, the FMU holds it exactly"] += 1


@settings(PROPERTY, max_examples=30)
@given(text=NUMBER_TEXT, option=st.sampled_from(["--stop-time", "--set"]))
def test_run_arguments_give_a_result_or_one_line(tmp_path_factory, text, option):
    out_dir = tmp_path_factory.mktemp("out")
    argv = ["run", ORCHESTRATION / "deployment.ssd", "--output", out_dir]
    stop = 2.0
    if option == "--stop-time":
        argv += ["--stop-time", text]
        meaning = exact("Real", text)
        if meaning is not None and 0 < meaning <= 5:
            stop = float(meaning)
        elif meaning is not None and meaning > 5:  # a valid but long run: not here
            return
    else:
        argv += ["--stop-time", "2", "--set", f"tether.alpha={text}"]
    status, out, err = main(*argv)
    outcome = check_outcome(status, out, err, out_dir / "deployment.csv", None, stop)
    TALLY[f"{option}, {outcome}"] += 1


def test_zz_report_the_tallies():
    """Runs last in this file: the counts of examples and their outcomes."""
    print("\nfront-door property tests, examples by outcome:")
    for key, count in sorted(TALLY.items()):
        print(f"  {count:4d}  {key}")
    if TALLY:
        assert not any("Traceback" in k for k in TALLY)
