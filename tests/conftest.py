"""Shared test fixtures (where the real measured data lives, a CLI runner) and how the suite is spread over
pytest-xdist workers (see docs/testing.md)."""

from __future__ import annotations

import os
import subprocess
import sys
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
# The files below are long lists of independent tests whose module fixtures are cheap next to the tests
# themselves: their tests are handed out one by one, so that the two workers finish together.
SPREAD_TEST_BY_TEST = {
    "test_scan_cli.py",
    "test_controller.py",
}
# Work units are handed out in collection order, so the longest go first (longest-processing-time-first
# keeps one worker from starting a long file as the other runs out of work). Seconds of one serial run on
# the 2-core machine (the table in docs/testing.md); a file not listed counts as short. A stale figure
# costs only time, never a result.
FILE_SECONDS = {
}


def _file_of(nodeid: str) -> str:
    return nodeid.split("::", 1)[0].rsplit("/", 1)[-1]


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    # a stable sort: a file's tests keep their order
    items.sort(key=lambda item: -FILE_SECONDS.get(_file_of(item.nodeid), 0.0))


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


@pytest.fixture
def cli():
    return run_cli
