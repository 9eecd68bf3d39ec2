"""How tests/conftest.py spreads the suite over xdist workers, checked by running a small suite with it.

An inner pytest (pytester, in a subprocess) gets this repository's real conftest.py and two test files named
after two of the suite's: ``test_rig.py`` (one work unit) and ``test_scan_cli.py`` (spread test by test).
Each inner test writes down which worker ran it and what it saw.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

pytest.importorskip("xdist")
pytest_plugins = ["pytester"]

CONFTEST = Path(__file__).with_name("conftest.py")

RECORDING_TEST = """
import json, os, time
from pathlib import Path

def _record(name, pause):
    time.sleep(pause)
    with open(Path(__file__).with_name("runs.jsonl"), "a") as f:
        f.write(json.dumps({{"test": name, "worker": os.environ.get("PYTEST_XDIST_WORKER"),
                             "blas": os.environ.get("OPENBLAS_NUM_THREADS")}}) + "\\n")

{tests}
"""


def _suite(pytester, seconds: dict | None = None) -> None:
    pytester.makeconftest(CONFTEST.read_text())
    if seconds is not None:
        (pytester.path / "file_seconds.json").write_text(json.dumps({"seconds": seconds}))
    quick = "\n".join(f"def test_r{k}():\n    _record('rig{k}', 0.0)\n" for k in range(6))
    slow = "\n".join(f"def test_s{k}():\n    _record('scan{k}', 0.3)\n" for k in range(8))
    pytester.makepyfile(test_rig=RECORDING_TEST.format(tests=quick), test_scan_cli=RECORDING_TEST.format(tests=slow))


def _runs(pytester) -> list[dict]:
    return [json.loads(line) for line in (pytester.path / "runs.jsonl").read_text().splitlines()]


def test_a_file_stays_on_one_worker_and_a_spread_file_uses_both(pytester, monkeypatch):
    monkeypatch.delenv("OPENBLAS_NUM_THREADS", raising=False)
    _suite(pytester)
    result = pytester.runpytest_subprocess("-p", "xdist", "-n", "2", "--dist", "loadscope", "--no-loadscope-reorder")
    result.assert_outcomes(passed=14)
    runs = _runs(pytester)
    rig = {r["worker"] for r in runs if r["test"].startswith("rig")}
    scan = {r["worker"] for r in runs if r["test"].startswith("scan")}
    assert len(rig) == 1, runs            # one work unit: its module fixtures are made once
    assert scan == {"gw0", "gw1"}, runs   # spread: both workers took some of its tests
    assert {r["blas"] for r in runs} == {"1"}  # one OpenBLAS thread per worker


def test_longest_files_are_collected_first_and_a_broken_table_changes_nothing(pytester):
    _suite(pytester, seconds={"test_scan_cli.py": 50.0, "test_rig.py": 1.0})
    order = [line.split("::")[0] for line in pytester.runpytest_subprocess("--collect-only", "-q").outlines
             if "::" in line]
    assert order == ["test_scan_cli.py"] * 8 + ["test_rig.py"] * 6
    (pytester.path / "file_seconds.json").write_text("{not json")
    order = [line.split("::")[0] for line in pytester.runpytest_subprocess("--collect-only", "-q").outlines
             if "::" in line]
    assert order == ["test_rig.py"] * 6 + ["test_scan_cli.py"] * 8   # collection order


def test_record_file_seconds_writes_the_table(pytester):
    _suite(pytester)
    out = pytester.path / "recorded.json"
    pytester.runpytest_subprocess("--record-file-seconds", str(out), "-k", "s0 or r0").assert_outcomes(passed=2)
    table = json.loads(out.read_text())
    assert set(table["seconds"]) == {"test_rig.py", "test_scan_cli.py"}
    assert table["seconds"]["test_scan_cli.py"] >= 0.3 > table["seconds"]["test_rig.py"]
