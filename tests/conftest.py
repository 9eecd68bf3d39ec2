"""Shared test fixtures (where the real measured data lives, a CLI runner) and how the suite is spread over
pytest-xdist workers (see docs/testing.md)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = Path(os.environ.get("DRAPE_SHARED_DATA", REPO.parent / "shared" / "data"))

# ------------------------------------------------------------------------------ spreading over workers
# pyproject's addopts run the suite on up to two xdist workers (``--dist loadscope``, scheduled by the class
# below). Each test file is one work unit by default: its module-scoped fixtures (a rendered scan, a built
# database, a fitted drape) are then made once, not once per worker, and its tests run in file order.
# (xdist's own ``--dist loadgroup`` with ``xdist_group`` marks would say the same, but it silently stops
# grouping under pytest 9.2: pytest-xdist issue #1386.)
#
# The files below are lists of independent tests with no module-scoped fixture (or a cheap one): their
# tests are handed out one by one, so that a long file does not hold one worker while the other idles.
SPREAD_TEST_BY_TEST = {
    "test_controller.py",
    "test_discover_cli.py",
    "test_discover_placement.py",
    "test_discover_profile.py",
    "test_discover_select.py",
    "test_fit_floor.py",
    "test_scan_cli.py",          # its module fixture is one small scan (~5 s of CPU)
    "test_sim_physics.py",
    "test_sim_solver.py",
    "test_tryon_cli.py",
    "test_tryon_model.py",
}
# Work units are handed out in collection order, so the longest files go first (longest-processing-time
# first: no worker starts a long file while the other runs out of work). tests/file_seconds.json holds each
# file's seconds from a whole run (rewrite it with ``--record-file-seconds tests/file_seconds.json``); a
# file it does not list counts as short. A stale figure costs time, never a result.
FILE_SECONDS_JSON = Path(__file__).with_name("file_seconds.json")


def _file_of(nodeid: str) -> str:
    return nodeid.split("::", 1)[0].rsplit("/", 1)[-1]


def _file_seconds() -> dict[str, float]:
    try:
        return {name: float(sec) for name, sec in json.loads(FILE_SECONDS_JSON.read_text())["seconds"].items()}
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return {}  # no table (or a broken one): collection order


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption("--record-file-seconds", metavar="PATH", default=None,
                     help="write each test file's seconds (setup + call + teardown of its tests) as JSON, "
                          "the table tests/conftest.py orders the work by")


def pytest_configure(config: pytest.Config) -> None:
    # One core per xdist worker: numpy's OpenBLAS (and anything on OpenMP) would start a thread per core in
    # each worker, and two workers' threads would then fight over two cores (OpenBLAS threads spin while
    # they wait). Set on the controller, before the workers start, so that they and every subprocess they
    # start inherit it; a value already in the environment wins.
    # (a worker is told by its workerinput, not by PYTEST_XDIST_WORKER: a pytest started inside a worker,
    # as tests/test_scheduling.py does, inherits that variable but is a controller of its own)
    if config.getoption("tx", None) and not hasattr(config, "workerinput"):
        # (and the simulator's CPU batches, which sim.batch would otherwise spread over every core in each worker)
        for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "WORKBENCH_THREADS"):
            os.environ.setdefault(var, "1")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    seconds = _file_seconds()
    items.sort(key=lambda item: -seconds.get(_file_of(item.nodeid), 0.0))  # stable: a file keeps its order


_recorded: dict[str, float] = {}
_started = time.monotonic()


def pytest_runtest_logreport(report: pytest.TestReport) -> None:
    # on the xdist controller this sees every worker's reports
    _recorded[_file_of(report.nodeid)] = _recorded.get(_file_of(report.nodeid), 0.0) + report.duration


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    path = session.config.getoption("record_file_seconds")
    if path and not hasattr(session.config, "workerinput"):  # the controller (or a run without xdist)
        table = {"note": "seconds per test file of one whole run, written by pytest --record-file-seconds; "
                         "tests/conftest.py hands out the longest files first",
                 "wall_seconds": round(time.monotonic() - _started, 1),
                 "load_average_at_the_end": [round(x, 2) for x in os.getloadavg()],
                 "seconds": {k: round(v, 1) for k, v in sorted(_recorded.items(), key=lambda kv: -kv[1])}}
        Path(path).write_text(json.dumps(table, indent=1) + "\n")


@pytest.hookimpl(optionalhook=True)  # an xdist hook: unknown (and unused) when xdist is not installed
def pytest_xdist_make_scheduler(config: pytest.Config, log):
    if config.getoption("dist") != "loadscope":
        return None  # a --dist given on the command line wins
    from xdist.scheduler import LoadScopeScheduling

    class FileUnits(LoadScopeScheduling):
        """A test file is one work unit, or each of its tests is one when the file is spread."""

        def _split_scope(self, nodeid: str) -> str:
            return nodeid if _file_of(nodeid) in SPREAD_TEST_BY_TEST else nodeid.split("::", 1)[0]

    return FileUnits(config, log)


# ------------------------------------------------------------------------------ fixtures
@pytest.fixture(scope="session")
def shared_data() -> Path:
    """The real Cusick data (../shared/data). Missing data fails in CI and skips elsewhere."""
    if not (SHARED_DATA / "cusick_bdp").is_dir():
        message = f"real data not found at {SHARED_DATA} (set DRAPE_SHARED_DATA)"
        if os.environ.get("CI"):
            pytest.fail(message)
        pytest.skip(message)
    return SHARED_DATA


def cusick_capture(shared_data: Path, fabric: int = 1, capture: int = 0):
    """One real drape of ../shared/data/cusick_bdp as stored (no welding or checks), a trimesh."""
    import numpy as np
    import trimesh

    d = np.load(shared_data / "cusick_bdp" / f"fabric_{fabric:02d}.npz")
    v = d["vertices"][d["v_start"][capture]:d["v_start"][capture + 1]].astype(float)
    f = d["faces"][d["f_start"][capture]:d["f_start"][capture + 1]]
    return trimesh.Trimesh(v, f, process=False)


def run_cli(*args: str, cwd: Path | None = None, timeout: float = 600) -> subprocess.CompletedProcess:
    """Run ``workbench ARGS`` in a real subprocess, as a user or another tool would."""
    return subprocess.run(
        [sys.executable, "-m", "workbench", *args],
        cwd=cwd or REPO,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def refused_in_process(capsys, argv: list[str]) -> str:
    """Run ``workbench.cli.main(argv)`` in-process and assert DESIGN §5's answer to bad input: exit 2 and a
    single ``error:`` line on stderr, no traceback. Returns that line."""
    from workbench.cli import main

    rc = main(argv)
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert rc == 2, err
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert "Traceback" not in err
    return lines[0]


@pytest.fixture
def cli():
    return run_cli
