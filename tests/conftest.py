"""Shared test fixtures: where the real measured data lives, and a CLI runner."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = Path(os.environ.get("DRAPE_SHARED_DATA", REPO.parent / "shared" / "data"))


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
