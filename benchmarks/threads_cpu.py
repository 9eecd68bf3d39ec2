"""The CPU threads of sim.batch, side by side on this machine (session 10): one process at a time, first on one thread
(WORKBENCH_THREADS=1), then on every core, for a batch of drapes to equilibrium, `workbench fit` of fabrics 3 and 1 and
`workbench discover` of fabric 6. Writes one JSON file with wall, user and system seconds (/usr/bin/time) and the load
average of each run, and checks that the two runs' results agree:

    python benchmarks/threads_cpu.py OUT.json
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DATA = REPO.parent / "shared" / "data" / "cusick_bdp"


def timed(cmd: list[str], threads: int) -> dict:
    env = dict(os.environ, WORKBENCH_THREADS=str(threads), PYTHONPATH=str(REPO))
    with tempfile.NamedTemporaryFile(suffix=".time") as tf:
        load = os.getloadavg()
        subprocess.run(["/usr/bin/time", "-f", "%e %U %S", "-o", tf.name, *cmd], env=env, check=True,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        wall, user, sys_s = (float(x) for x in Path(tf.name).read_text().split()[-3:])
    return {"threads": threads, "wall_s": wall, "user_s": user, "sys_s": sys_s, "load_average_at_start": load}


def main(out: str) -> int:
    from sim.batch import cpu_threads

    cores = cpu_threads()
    py = sys.executable
    result = {"machine": os.uname().nodename, "cores": cores, "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "runs": []}
    with tempfile.TemporaryDirectory() as tmp:
        batch = [py, "-c", "import json, sys; from workbench.bench.sim import _threaded_batch; "
                           "json.dump(_threaded_batch(8, 0.006), open(sys.argv[1], 'w'))", f"{tmp}/batch.json"]
        t = timed(batch, cores)  # the batch times both thread counts itself
        result["runs"].append({"what": "equilibrium batch of 8 drapes, c = 0.8-4 cm, 6 mm (in one process)",
                               **json.loads(Path(f"{tmp}/batch.json").read_text()), "process": t})
        jobs = [("fit fabric_03", ["fit", str(DATA / "fabric_03.npz")]),
                ("fit fabric_01", ["fit", str(DATA / "fabric_01.npz")]),
                ("discover fabric_06", ["discover", str(DATA / "fabric_06.npz")])]
        for name, args in jobs:
            row = {"what": f"workbench {name}", "runs": []}
            outs = []
            for threads in (1, cores):
                path = f"{tmp}/{name.replace(' ', '_')}_{threads}.json"
                row["runs"].append(timed([py, "-m", "workbench", *args, "--json", path], threads))
                doc = json.loads(Path(path).read_text())
                doc.pop("timing", None)
                for key in ("seconds", "cpu_seconds", "simulation_seconds", "elapsed_s", "cpu_s", "wall_s"):
                    doc.pop(key, None)
                outs.append(doc)
            row["wall_speedup"] = row["runs"][0]["wall_s"] / row["runs"][1]["wall_s"]
            row["same_result_except_times"] = _same(outs[0], outs[1])
            result["runs"].append(row)
            print(json.dumps(row), flush=True)
    result["load_average_at_end"] = os.getloadavg()
    Path(out).write_text(json.dumps(result, indent=1))
    return 0


def _same(a, b, path="") -> bool:
    """Equal apart from timing fields anywhere in the document (names ending in _s or seconds)."""
    if isinstance(a, dict) and isinstance(b, dict):
        keys = {k for k in a.keys() | b.keys() if not (k.endswith("_s") or "seconds" in k or k in ("timing", "started"))}
        return all(_same(a.get(k), b.get(k), f"{path}/{k}") for k in keys)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y, f"{path}[{i}]") for i, (x, y) in enumerate(zip(a, b)))
    if a != b:
        print(f"differs at {path}: {str(a)[:80]} vs {str(b)[:80]}", file=sys.stderr)
    return a == b


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
