"""What the chunked simulator studies (benchmarks/sim_clamp9.py, sim_pert11.py, sim_modes11.py) share: one JSON line
per chunk, stamped with the load average and the time, so that a long study can run in chunks of a few minutes and
its CPU figures be read against the load; the two timed chunks the drape studies run, a refinement cell and the
DC curve; and the two summaries their tables use (standard error, histogram). Run the studies as scripts
(``PYTHONPATH=. python benchmarks/STUDY.py ...``): this directory is then on ``sys.path``."""

from __future__ import annotations

import json
import os
import time

import numpy as np

DC_CURVE_LENGTHS = (0.008, 0.01, 0.012, 0.015, 0.02, 0.025, 0.03, 0.035, 0.04)  # m, issue #3's 0.8-4 cm


def brief(row: dict) -> dict:
    """The console echo of a row: without lists of 13 or more entries (per-seed data of the longer chunks)."""
    return {k: v for k, v in row.items() if not isinstance(v, list) or len(v) < 13}


def append_row(path: str, row: dict, echo=brief) -> None:
    """Append ``row`` with the load average and the time as one JSON line to ``path``, and print ``echo(row)``."""
    row = {**row, "load_average": list(os.getloadavg()), "time": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
    with open(path, "a") as fh:
        fh.write(json.dumps(row) + "\n")
    print(json.dumps(echo(row)), flush=True)


def timed_refinement(c: float, h: float, seeds, params_kw: dict) -> dict:
    """One cell of ``sim.validate.refinement`` (bending length ``c``, spacing ``h``, the model ``params_kw``):
    its per-seed row without the difference column, with the seeds and the process CPU and wall seconds."""
    from sim.validate import refinement

    t0, w0 = time.process_time(), time.perf_counter()
    r = refinement((c,), list(seeds), (h,), params_kw)
    row = r["by_bending_length"][str(c)][str(h)]
    row.pop("difference_points", None)
    return {"seeds": r["seeds"], **row, "process_cpu_s": time.process_time() - t0,
            "wall_s": time.perf_counter() - w0}


def timed_dc_curve(params_kw: dict) -> dict:
    """``sim.validate.dc_curve`` over :data:`DC_CURVE_LENGTHS`, 6 seeds, with the process CPU and wall seconds."""
    from sim.validate import dc_curve

    t0, w0 = time.process_time(), time.perf_counter()
    r = dc_curve(list(DC_CURVE_LENGTHS), list(range(6)), params_kw=params_kw)
    return {**r, "process_cpu_s": time.process_time() - t0, "wall_s": time.perf_counter() - w0}


def standard_error(x) -> float:
    """Standard error of the mean of ``x``; NaN for fewer than two values."""
    x = np.asarray(x, dtype=float)
    return float(x.std(ddof=1) / np.sqrt(len(x))) if len(x) > 1 else float("nan")


def histogram(values) -> dict:
    """{str(value): count} in sorted order (node-count histograms)."""
    values = list(values)
    return {str(v): values.count(v) for v in sorted(set(values))}
