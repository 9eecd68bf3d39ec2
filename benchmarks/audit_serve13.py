"""Session-13 audit of ``workbench serve`` (docs/audit_session13.md): start it on a free port in the background,
check that it answers HTTP, then stop it with SIGINT (and a second start with SIGTERM) and record how it went:
exit code, seconds to exit, stderr's last lines, whether the port is free again and whether a child process
outlived it. Then Ctrl-C a small ``workbench scan`` mid-way and resume it. (Started from Python, not with a
shell's ``&``: a non-interactive shell starts background jobs with SIGINT ignored, so Ctrl-C never arrives.)

    PYTHONPATH=$PWD python benchmarks/audit_serve13.py --out benchmarks/results/audit_session13_serve.json
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def port_free(port: int) -> bool:
    with socket.socket() as s:
        try:
            s.bind(("127.0.0.1", port))
            return True
        except OSError:
            return False


def children_of(pid: int) -> list[int]:
    out = subprocess.run(["ps", "-o", "pid=", "--ppid", str(pid)], capture_output=True, text=True).stdout
    return [int(p) for p in out.split()]


def one_run(sig: signal.Signals, work: Path, timeout: float = 90) -> dict:
    port = free_port()
    env = {**os.environ, "PYTHONPATH": str(REPO), "WORKBENCH_CATALOGUE": str(work / "catalogue.sqlite")}
    t0 = time.perf_counter()
    proc = subprocess.Popen(["nice", "-n", "5", sys.executable, "-m", "workbench", "serve", "--port", str(port),
                             "--work-dir", str(work / "session")], cwd=work, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    answered, status, body_start, first_answer_s = False, None, "", None
    while time.perf_counter() - t0 < timeout and proc.poll() is None:
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=2) as resp:
                status, body_start = resp.status, resp.read(200).decode(errors="replace")
                answered, first_answer_s = True, time.perf_counter() - t0
                break
        except OSError:
            time.sleep(0.5)
    kids = children_of(proc.pid)
    time.sleep(1.0)
    t_sig = time.perf_counter()
    proc.send_signal(sig)
    try:
        out, err = proc.communicate(timeout=30)
        rc = proc.returncode
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        rc = "did not exit within 30 s (killed)"
    exit_s = time.perf_counter() - t_sig
    time.sleep(0.5)
    leftover = [k for k in kids if Path(f"/proc/{k}").exists()]
    return {"signal": sig.name, "port": port, "answered_http": answered, "http_status": status,
            "body_start": body_start[:120], "first_answer_s": first_answer_s, "rc": rc,
            "exit_s_after_signal": round(exit_s, 2), "port_free_after": port_free(port),
            "children_before_signal": kids, "children_left": leftover,
            "traceback": "Traceback" in err, "stderr_tail": err.splitlines()[-4:], "stdout_tail": out.splitlines()[-2:],
            "load_avg": os.getloadavg()[0]}


def scan_interrupt(work: Path, after_s: float = 9.0) -> dict:
    """Ctrl-C (SIGINT) a small virtual-rig scan mid-way, then ``--resume`` it: exit codes, the last stderr
    lines, the scan.json status between, and whether the resumed scan finishes processed."""
    env = {**os.environ, "PYTHONPATH": str(REPO), "WORKBENCH_CATALOGUE": str(work / "catalogue.sqlite")}
    out = work / "scan_int"
    argv = [sys.executable, "-m", "workbench", "scan", "--out", str(out), "--levels", "6", "--scale", "0.25"]
    proc = subprocess.Popen(["nice", "-n", "5", *argv], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    time.sleep(after_s)
    t_sig = time.perf_counter()
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    exit_s = time.perf_counter() - t_sig
    record = json.loads((out / "scan.json").read_text()) if (out / "scan.json").is_file() else {}
    levels = [lv.get("status") for lv in record.get("levels", [])]
    resumed = subprocess.run(["nice", "-n", "5", *argv[:6], "--resume", "--json", "-"], env=env,
                             capture_output=True, text=True, timeout=300)
    try:
        status = json.loads(resumed.stdout).get("status")
    except ValueError:
        status = None
    return {"interrupt_rc": proc.returncode, "exit_s_after_signal": round(exit_s, 2),
            "interrupt_traceback": "Traceback" in err, "interrupt_stderr_tail": err.splitlines()[-3:],
            "status_after_interrupt": record.get("status"), "levels_after_interrupt": levels,
            "resume_rc": resumed.returncode, "resume_status": status,
            "resume_stderr_tail": resumed.stderr.splitlines()[-2:], "load_avg": os.getloadavg()[0]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(REPO / "benchmarks" / "results" / "audit_session13_serve.json"))
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="audit_serve13_") as tmp:
        runs = [one_run(signal.SIGINT, Path(tmp)), one_run(signal.SIGTERM, Path(tmp))]
        scan = scan_interrupt(Path(tmp))
    Path(args.out).write_text(json.dumps({"serve": runs, "scan_interrupt": scan}, indent=2) + "\n")
    print(json.dumps({"serve": runs, "scan_interrupt": scan}, indent=2))


if __name__ == "__main__":
    main()
