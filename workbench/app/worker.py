"""Run a long computation in a spawned worker process, so that Stop ends it at once.

The fit and discovery run for minutes and have no cancellation hook of their own. In a worker process,
Stop simply terminates them; their progress lines (which they write to stderr) come back through a queue
and become the job's progress. :func:`run_command` runs a ``workbench`` sub-command exactly as the CLI
does (its ``run(args)``), which makes the button and its headless equivalent the same code.
"""

from __future__ import annotations

import multiprocessing
import queue
import sys
import traceback
from typing import Callable

from scanner_io.errors import InputError


class _QueueWriter:
    """A text stream that forwards whole lines to a queue (the worker's stderr)."""

    def __init__(self, q):
        self.q, self.buffer = q, ""

    def write(self, text: str) -> int:
        self.buffer += text.replace("\r", "\n")
        while "\n" in self.buffer:
            line, self.buffer = self.buffer.split("\n", 1)
            if line.strip():
                self.q.put(("line", line.strip()))
        return len(text)

    def flush(self) -> None:
        pass


def _main(target: Callable, args: tuple, q) -> None:
    sys.stderr = _QueueWriter(q)
    try:
        q.put(("result", target(q, *args)))
    except InputError as exc:
        q.put(("error", str(exc)))
    except BaseException:  # noqa: BLE001 - report any failure to the parent instead of dying silently
        q.put(("bug", traceback.format_exc()))


def run_in_worker(target: Callable, args: tuple, ctx, on_message: Callable[[str, object], None],
                  name: str = "workbench-worker", latest_only: tuple[str, ...] = ()):
    """Run ``target(q, *args)`` (a module-level function) in a spawned process and return its result.

    ``on_message(kind, payload)`` gets the worker's ``("line", text)`` stderr lines and anything else the
    target puts on ``q``, in order. Of the kinds in ``latest_only`` (live views) only the newest of those
    already waiting is passed on, so a slow consumer skips stale ones instead of falling behind. Stop
    (``ctx``) terminates the worker; its InputError comes back as InputError.
    """
    mp = multiprocessing.get_context("spawn")  # no fork: the server has threads (viser, Warp)
    q = mp.Queue()
    proc = mp.Process(target=_main, args=(target, args, q), daemon=True, name=name)
    proc.start()
    try:
        while True:
            try:
                waiting = [q.get(timeout=0.2)]
            except queue.Empty:
                ctx.check()  # Stop: the finally below terminates the worker
                if not proc.is_alive():
                    raise RuntimeError(f"the worker process exited with code {proc.exitcode}") from None
                continue
            ctx.check()  # Stop, also while messages keep coming
            waiting += _drain(q)
            for k, (kind, payload) in enumerate(waiting):
                if kind == "result":
                    return payload
                if kind == "error":
                    raise InputError(payload)
                if kind == "bug":
                    sys.stderr.write(payload)
                    raise RuntimeError(payload.strip().splitlines()[-1])
                if kind in latest_only and any(later == kind for later, _ in waiting[k + 1:]):
                    continue  # a newer one of this live view is already here
                on_message(kind, payload)
    finally:
        if proc.is_alive():
            proc.terminate()
        proc.join(5)


def _drain(q, limit: int = 1000) -> list:
    """The messages already waiting on ``q``, taken without blocking."""
    out = []
    while len(out) < limit:
        try:
            out.append(q.get_nowait())
        except queue.Empty:
            break
    return out


def _command(q, argv: list[str]):
    from workbench.cli import build_parser

    args = build_parser().parse_args(argv)
    return args._run(args)


def run_command(argv: list[str], ctx, on_line: Callable[[str], None], name: str = "workbench-worker") -> dict:
    """``workbench ARGV`` (its ``run(args)``, without writing JSON) in a worker; returns its result dict."""
    return run_in_worker(_command, (list(argv),), ctx, lambda kind, text: on_line(text) if kind == "line" else None,
                         name=name)
