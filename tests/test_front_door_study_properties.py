"""Property-based tests of the front door (hypothesis, derandomised), study files and FMU
archives as inputs (issue 16), each checked by the real command in a subprocess with an
empty TMPDIR of its own:

- a small valid study file (the Crasher, two runs), mutated: keys dropped, duplicated
  under another name, values retyped (text, integers, floats, booleans, lists, tables),
  huge and tiny numbers, nan and inf, long strings, empty tables; through `cosim study`
  up to the moment its cluster would start (reading the file, the design, the preflight,
  the study's folder's first files, which `--dry-run` does not write; a Dask cluster per
  example would not fit the time);
- a copy of build/fmus/AttitudeRamp.fmu, mutated: members dropped, renamed to absolute
  or '..' paths, the archive truncated, bytes flipped, the model description cut or
  mangled; through `cosim validate` and `cosim info` (each archive through both).

The property: success (exit 0; for `validate` also exit 1, a finding on stdout), or exit 2
with exactly one line on stderr; never a traceback, never another status, and nothing
left in the empty TMPDIR. The tallies are printed at the end (pytest -s)."""

from __future__ import annotations

import io
import json
import math
import os
import subprocess
import sys
import tomllib
import zipfile
from collections import Counter
from pathlib import Path

import pytest
from conftest import fmu_path
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_studies import crasher_study
from test_study_resume import crash_folder  # noqa: F401 - the module's fixture

TALLY: Counter = Counter()
PROPERTY = settings(deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.too_slow,
                                           HealthCheck.function_scoped_fixture])
# `cosim study` as it is, but stopped where its cluster would start (exit 0: accepted)
STUDY_UP_TO_THE_CLUSTER = (
    "import contextlib, sys\n"
    "from cosim.studies import dask_run\n"
    "@contextlib.contextmanager\n"
    "def no_cluster(*args, **kwargs):\n"
    "    raise SystemExit(0)\n"
    "    yield\n"
    "dask_run.cluster_client = no_cluster\n"
    "from cosim import cli\n"
    "sys.exit(cli.main(sys.argv[1:]))\n")


def cosim(argv: list, temp: Path, code: str | None = None) -> subprocess.CompletedProcess:
    temp.mkdir()
    command = [sys.executable, "-c", code] if code else [sys.executable, "-m", "cosim.cli"]
    return subprocess.run([*command, *map(str, argv)], capture_output=True, text=True,
                          timeout=120, env=os.environ | {"TMPDIR": str(temp)})


def check_outcome(result: subprocess.CompletedProcess, temp: Path, allowed: tuple) -> str:
    assert result.returncode in allowed, (result.returncode, result.stderr[-3000:])
    assert "Traceback" not in result.stderr, result.stderr[-3000:]
    assert list(temp.iterdir()) == [], list(temp.iterdir())
    if result.returncode == 2:
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("cosim: "), result.stderr[-3000:]
        return "refused (exit 2, one line)"
    assert result.stderr.strip() == "", result.stderr[-3000:]
    return "accepted (exit 0)" if result.returncode == 0 else "validate: not valid (exit 1)"


# ---- study files ------------------------------------------------------------------------
def toml_value(value) -> str:
    """A value as TOML inline text (tables inline, keys quoted)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf") \
            if math.isinf(value) else repr(value)
    if isinstance(value, str):
        return json.dumps(value)  # a TOML basic string
    if isinstance(value, list):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    return "{" + ", ".join(f"{json.dumps(k)} = {toml_value(v)}" for k, v in value.items()) + "}"


def toml_text(document: dict) -> str:
    return "".join(f"{json.dumps(k)} = {toml_value(v)}\n" for k, v in document.items())


ANY_VALUE = st.one_of(
    st.text(max_size=20), st.sampled_from(["", "x" * 5000, "../x", "/tmp", "9**9**9", "1e999",
                                           "nan", "x.value", "final", "y_end", "0.01"]),
    st.integers(), st.sampled_from([0, -1, 1, 2**63 - 1, -2**63, 10**6, 10**12]),
    st.floats(), st.sampled_from([0.0, -0.0, 1e308, -1e308, 5e-324, 1e-300, math.nan,
                                  math.inf, -math.inf, 0.01]),
    st.booleans(), st.just([]), st.just({}),
    st.lists(st.one_of(st.integers(-5, 5), st.floats(-5, 5), st.text(max_size=5)), max_size=4),
    st.dictionaries(st.sampled_from(["values", "low", "high", "from", "to", "count", "name"]),
                    st.one_of(st.integers(-3, 3), st.floats(), st.text(max_size=4)),
                    max_size=3))


def places(node, path=()) -> list[tuple]:
    """Every key or index path in the document, parents before children."""
    out = []
    items = node.items() if isinstance(node, dict) else enumerate(node) \
        if isinstance(node, list) else ()
    for key, child in items:
        out.append((*path, key))
        out += places(child, (*path, key))
    return out


def mutate_study(data, document: dict) -> list[str]:
    done = []
    for _ in range(data.draw(st.integers(1, 3))):
        spots = places(document)
        if not spots:
            break
        path = data.draw(st.sampled_from(spots))
        parent = document
        for key in path[:-1]:
            parent = parent[key]
        key = path[-1]
        operation = data.draw(st.sampled_from(["drop", "duplicate", "retype", "retype"]))
        if operation == "drop":
            del parent[key]
        elif operation == "duplicate" and isinstance(parent, dict):
            parent[data.draw(st.sampled_from([f"{key}_2", "name", "scenario", "x", "values",
                                              "extends", "count", "kind"]))] = parent[key]
        elif operation == "duplicate":
            parent.append(parent[key])
        else:
            parent[key] = data.draw(ANY_VALUE)
        done.append(f"{operation} {'.'.join(map(str, path))}")
    return done


def test_mutated_study_files_are_accepted_or_refused_in_one_line(crash_folder,  # noqa: F811
                                                                  tmp_path):
    base = crasher_study(crash_folder, [1.0, 2.0], name="prop", step_delay=0.0)
    document = tomllib.loads(base.read_text())
    counter = iter(range(10**6))

    @settings(PROPERTY, max_examples=25)
    @given(data=st.data())
    def run(data):
        mutated = json.loads(json.dumps(document))
        what = mutate_study(data, mutated)
        n = next(counter)
        path = base.parent / f"prop_{n}.toml"
        path.write_text(toml_text(mutated))
        temp = tmp_path / f"tmp_{n}"
        result = cosim(["study", path, "--output", tmp_path / f"out_{n}", "--workers", "1",
                        "--no-progress"], temp, STUDY_UP_TO_THE_CLUSTER)
        outcome = check_outcome(result, temp, (0, 2))
        TALLY[f"study file, {outcome}"] += 1
        for operation in what:
            TALLY[f"study file mutation: {operation.split()[0]}"] += 1
    run()


# ---- FMU archives -----------------------------------------------------------------------
MODEL_DESCRIPTION = "modelDescription.xml"


def mutate_archive(data, original: bytes) -> tuple[bytes, str]:
    with zipfile.ZipFile(io.BytesIO(original)) as archive:
        members = [(info, archive.read(info)) for info in archive.infolist()]
    names = [info.filename for info, _ in members]
    operation = data.draw(st.sampled_from(["drop", "rename", "truncate", "flip", "cut xml",
                                           "mangle xml", "mangle xml"]))
    if operation in ("truncate", "flip"):
        blob = bytearray(original)
        if operation == "truncate":
            return bytes(blob[:data.draw(st.integers(0, len(blob) - 1))]), operation
        for _ in range(data.draw(st.integers(1, 8))):
            where = data.draw(st.one_of(st.integers(0, len(blob) - 1),
                                        st.integers(max(0, len(blob) - 2000), len(blob) - 1)))
            blob[where] ^= 1 << data.draw(st.integers(0, 7))
        return bytes(blob), operation
    target = MODEL_DESCRIPTION if "xml" in operation else data.draw(st.sampled_from(names))
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as new:
        for info, content in members:
            if info.filename != target:
                new.writestr(info, content)
            elif operation == "rename":
                name = data.draw(st.sampled_from([f"/{target}", f"../{target}",
                                                  f"resources/../../{target}",
                                                  f"C:/{target}", f"a\\{target}",
                                                  f"{target}.old", f"x/{target}"]))
                new.writestr(name, content)
            elif operation == "cut xml":
                new.writestr(info, content[:data.draw(st.integers(0, len(content) - 1))])
            elif operation == "mangle xml":
                new.writestr(info, mangled(data, content))
            # drop: not written
    return out.getvalue(), f"{operation} {target}"


def mangled(data, xml: bytes) -> bytes:
    start = data.draw(st.integers(0, len(xml) - 1))
    end = data.draw(st.integers(start, min(len(xml), start + 200)))
    piece = data.draw(st.sampled_from([b"", b"<", b">", b"\"", b"&", b"\xff\xfe", b"]]>",
                                       b"<ScalarVariable/>", b"</fmiModelDescription>",
                                       b' valueReference="-1"', b' fmiVersion="3.0"',
                                       b"x" * 10000, b"\x00", b"<!DOCTYPE x [<!ENTITY a "
                                       b"'aaaaaaaaaa'>]>"]))
    return xml[:start] + piece + xml[end:]


def test_mutated_fmu_archives_are_valid_or_refused_in_one_line(tmp_path):
    original = fmu_path("AttitudeRamp").read_bytes()
    counter = iter(range(10**6))

    @settings(PROPERTY, max_examples=25)
    @given(data=st.data())
    def run(data):
        blob, what = mutate_archive(data, original)
        n = next(counter)
        fmu = tmp_path / f"case_{n}" / "AttitudeRamp.fmu"
        fmu.parent.mkdir()
        fmu.write_bytes(blob)
        temp = tmp_path / f"tmp_{n}"
        result = cosim(["validate", fmu], temp)
        outcome = check_outcome(result, temp, (0, 1, 2))
        if result.returncode == 0:
            assert "valid" in result.stdout
        TALLY[f"FMU archive, {outcome}"] += 1
        temp = tmp_path / f"tmp_info_{n}"
        listed = cosim(["info", fmu], temp)
        TALLY[f"FMU archive, info: {check_outcome(listed, temp, (0, 2))}"] += 1
        if listed.returncode == 0:  # what info lists, validate did not refuse as unreadable
            assert result.returncode in (0, 1), (result.stderr, listed.stdout[:300])
        TALLY[f"FMU archive mutation: {what.split()[0]}"] += 1
    run()


def test_zz_report_the_tallies():
    print("\nfront-door property tests (study files, FMU archives), examples by outcome:")
    for key, count in sorted(TALLY.items()):
        print(f"  {count:4d}  {key}")
    if not TALLY:
        pytest.skip("run with the property tests above")
