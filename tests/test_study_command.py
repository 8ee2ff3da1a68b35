"""`cosim study` on the command line (issue 16's remaining items): the dashboard's address,
--scheduler addresses refused in one line, the exit status on SIGINT and SIGTERM, and
messages that name the real problem."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import ORCHESTRATION
from test_studies import COSIM, crasher_study
from test_study_resume import crash_folder  # noqa: F401 - the module's fixture

from cosim.studies import dask_run

STUDIES = ORCHESTRATION / "studies"


def cosim(*argv, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([*COSIM, *map(str, argv)], capture_output=True, text=True,
                          timeout=timeout)


def assert_one_line(result: subprocess.CompletedProcess, says: str) -> None:
    assert result.returncode == 2, (result.stdout, result.stderr[-2000:])
    line, = result.stderr.strip().splitlines()
    assert line.startswith("cosim: ") and says in line and "Traceback" not in line, line


# ---- the dashboard ----------------------------------------------------------------------
def test_the_local_cluster_study_prints_one_dashboard_line(crash_folder, tmp_path):  # noqa: F811
    path = crasher_study(crash_folder, [1.0, 2.0], step_delay=0.0, name="dash")
    result = cosim("study", path, "--workers", "1", "--no-progress", "--output", tmp_path)
    assert result.returncode == 0, result.stderr[-2000:]
    lines = [line for line in result.stdout.splitlines() if line.startswith("dashboard")]
    assert len(lines) == 1, result.stdout
    line = lines[0]
    # bokeh is a dependency: the page at the address is Dask's dashboard, not its request
    # for bokeh (dashboard_page asked the scheduler what it serves there)
    assert re.fullmatch(r"dashboard: http://127\.0\.0\.1:\d+/status", line), line


class FakeClient:
    def __init__(self, link, page="dashboard"):
        self.link, self.page = link, page

    @property
    def dashboard_link(self):
        if isinstance(self.link, Exception):
            raise self.link
        return self.link

    def run_on_scheduler(self, function, path):
        assert function is dask_run.dashboard_page and path == "/status"
        if isinstance(self.page, Exception):
            raise self.page
        return self.page


@pytest.mark.parametrize(("link", "page", "says"), [
    ("http://10.0.0.5:8787/status", "dashboard", "dashboard: http://10.0.0.5:8787/status"),
    ("http://10.0.0.5:8787/status", OSError("gone"), "dashboard: http://10.0.0.5:8787/status"),
    ("http://h:8787/status", "missing-bokeh", "dashboard: http://h:8787/status (a page asking "
                                              "for bokeh"),
    ("http://h:8787/status", "none", "dashboard: none"),
    ("", "dashboard", "dashboard: none"), (None, "dashboard", "dashboard: none"),
    (KeyError("dashboard"), "dashboard", "dashboard: none")])
def test_the_dashboard_line_says_the_link_or_none(link, page, says):
    line = dask_run.dashboard_line(FakeClient(link, page))
    assert line.startswith(says) and "\n" not in line, line
    assert ("bokeh" in line) == (page == "missing-bokeh"), line


# ---- --scheduler ------------------------------------------------------------------------
@pytest.mark.parametrize(("address", "says"), [
    ("tcp://", "no host"), ("tcp://h:notaport", "port"), ("foo://h:1", "foo"),
    ("tcp://h:0", "port"), ("tcp://h:70000", "port"), ("tcp://h:1/x", "tcp://h:1/x"),
    ("h:8786", "tcp://host:8786"), ("tcp://:8786", "no host")])
def test_a_bad_scheduler_address_is_one_line(tmp_path, address, says):
    result = cosim("study", STUDIES / "slack-boundary.toml", "--scheduler", address,
                   "--output", tmp_path, timeout=60)
    assert_one_line(result, says)
    assert not list(tmp_path.iterdir())  # nothing written


@pytest.mark.parametrize("address", ["tcp://10.0.0.5:8786", "tcp://h", "tls://[::1]:8786",
                                     "tcp://my-host.example.org:8786", "ws://h:8786"])
def test_good_scheduler_addresses_pass_the_check(tmp_path, address):
    assert dask_run.StudySettings(tmp_path, scheduler=address).problems() == []


@pytest.mark.parametrize("dashboard", [True, False])
def test_a_given_scheduler_s_dashboard_is_printed_if_known(crash_folder, tmp_path,  # noqa: F811
                                                          dashboard):
    """`dask scheduler` with its dashboard on a port of its own, or with none, and a
    worker: the line gives that scheduler's dashboard, or says there is none."""
    dask = str(Path(sys.executable).with_name("dask"))
    env = os.environ | {"DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES": "0",
                        "DASK_DISTRIBUTED__SCHEDULER__WORKER_SATURATION": "1.0"}
    address_file = tmp_path / "scheduler.json"
    board = ["--dashboard-address", "127.0.0.1:0"] if dashboard else ["--no-dashboard"]
    processes = [subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", "0",
                                   *board, "--scheduler-file", str(address_file)], env=env,
                                  cwd=tmp_path, stdout=subprocess.DEVNULL,
                                  stderr=subprocess.DEVNULL)]
    try:
        deadline = time.monotonic() + 60
        while not address_file.is_file() and time.monotonic() < deadline:
            time.sleep(0.1)
        info = json.loads(address_file.read_text())
        processes.append(subprocess.Popen(
            [dask, "worker", info["address"], "--nthreads", "1", "--no-dashboard",
             "--host", "127.0.0.1", "--local-directory", str(tmp_path / "worker")],
            env=env, cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        path = crasher_study(crash_folder, [1.0], step_delay=0.0, name="remote")
        result = cosim("study", path, "--scheduler", info["address"], "--no-progress",
                       "--output", tmp_path / "out")
    finally:
        for process in reversed(processes):
            process.terminate()
        for process in processes:
            process.wait(timeout=30)
    assert result.returncode == 0, result.stderr[-2000:]
    lines = [line for line in result.stdout.splitlines() if line.startswith("dashboard: ")]
    assert len(lines) == 1, result.stdout
    if dashboard:
        port = info["services"]["dashboard"]
        assert lines[0].startswith(f"dashboard: http://127.0.0.1:{port}/status"), lines
    else:
        assert lines[0] == "dashboard: none (the scheduler serves no dashboard)", lines


# ---- --dry-run ----------------------------------------------------------------------------
def test_a_dry_run_says_what_would_run_and_writes_nothing(crash_folder, tmp_path):  # noqa: F811
    path = crasher_study(crash_folder, [1.0, 2.0], step_delay=0.0, name="dry")
    first = cosim("study", path, "--dry-run", "--output", tmp_path)
    assert first.returncode == 0, first.stderr
    assert "dry: 2 runs (1 case)" in first.stdout and "would run all 2" in first.stdout
    assert list(tmp_path.iterdir()) == []  # nothing written, no cluster started
    ran = cosim("study", path, "--workers", "1", "--no-progress", "--output", tmp_path)
    assert ran.returncode == 0, ran.stderr[-2000:]
    before = sorted((p.name, p.stat().st_mtime_ns) for p in (tmp_path / "dry").rglob("*"))
    assert "would run 0 of 2" in cosim("study", path, "--dry-run", "--output", tmp_path).stdout
    changed = crasher_study(crash_folder, [1.0, 2.5], step_delay=0.0, name="dry")
    again = cosim("study", changed, "--dry-run", "--output", tmp_path)
    assert "would run 1 of 2" in again.stdout, again.stdout
    assert sorted((p.name, p.stat().st_mtime_ns) for p in (tmp_path / "dry").rglob("*")) \
        == before
    bad = cosim("study", crasher_study(crash_folder, [], name="dry"), "--dry-run",
                "--output", tmp_path)
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1, bad.stderr
