"""The job runner of the workbench: one long job at a time on a worker thread, with progress and Stop.

GUI-free (no viser import); :class:`workbench.controller.Controller` owns one runner. A job function gets
a :class:`JobContext`: ``progress(fraction, message)`` and ``emit(event, payload)`` both raise
:class:`~workbench.app.adapters.Cancelled` once Stop was pressed, so a job ends at its next report.
"""

from __future__ import annotations

import dataclasses
import sys
import threading
import time
import traceback
from typing import Any, Callable

from scanner_io.errors import InputError
from workbench.app.adapters import Cancelled, Unavailable


class Busy(InputError):
    """Another job holds the rig and the worker thread."""


@dataclasses.dataclass
class Job:
    name: str
    status: str = "running"  # running | done | failed | cancelled
    progress: float = 0.0  # 0..1
    message: str = ""
    started: float = dataclasses.field(default_factory=time.monotonic)
    finished: float | None = None
    result: Any = None
    error: str | None = None

    def as_dict(self) -> dict:
        return {"name": self.name, "status": self.status, "progress": self.progress, "message": self.message,
                "seconds": (self.finished or time.monotonic()) - self.started, "error": self.error}


class JobContext:
    """What a job function gets: report progress, emit live results, and notice Stop."""

    def __init__(self, job: Job, stop: threading.Event, publish: Callable[[str, Any], None]):
        self.job, self._stop, self._publish = job, stop, publish

    @property
    def stopped(self) -> bool:
        return self._stop.is_set()

    def check(self) -> None:
        """Raise :class:`Cancelled` if Stop was pressed; long loops call this (or :meth:`progress`) often."""
        if self._stop.is_set():
            raise Cancelled()

    def progress(self, fraction: float, message: str = "") -> None:
        self.check()
        self.job.progress = float(min(max(fraction, 0.0), 1.0))
        if message:
            self.job.message = message
        self._publish("job", self.job.as_dict())

    def emit(self, event: str, payload: Any) -> None:
        self.check()
        self._publish(event, payload)


class JobRunner:
    """Runs one job at a time on a daemon thread; :meth:`stop` asks it to end at its next check."""

    def __init__(self, publish: Callable[[str, Any], None], on_finish: Callable[[Job], None]):
        self._publish, self._on_finish = publish, on_finish
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self.current: Job | None = None
        self.last: Job | None = None

    @property
    def running(self) -> bool:
        return self.current is not None

    def start(self, name: str, fn: Callable[[JobContext], Any]) -> Job:
        with self._lock:
            if self.current is not None:
                raise Busy(f"'{self.current.name}' is still running: wait for it or press Stop")
            job = Job(name)
            self.current, self._stop = job, threading.Event()
            context = JobContext(job, self._stop, self._publish)
            self._thread = threading.Thread(target=self._run, args=(job, fn, context),
                                            name=f"job-{name}", daemon=True)
        self._publish("job", job.as_dict())
        self._thread.start()
        return job

    def _run(self, job: Job, fn, context: JobContext) -> None:
        try:
            job.result = fn(context)
            job.status, job.progress = "done", 1.0
        except Cancelled:
            job.status, job.message = "cancelled", "stopped by the user"
        except BaseException as exc:  # noqa: BLE001 - a job must never take the server down
            job.status, job.error = "failed", _describe(exc)
            if not isinstance(exc, (InputError, Unavailable)):
                traceback.print_exc(file=sys.stderr)
            job.result = exc
        finally:
            job.finished = time.monotonic()
            with self._lock:
                self.current, self.last = None, job
            self._publish("job", job.as_dict())
            self._on_finish(job)

    def stop(self) -> bool:
        """Ask the running job to stop; False when nothing runs."""
        with self._lock:
            if self.current is None:
                return False
            self._stop.set()
            return True

    def wait(self, timeout: float | None = None) -> Job | None:
        """Block until the running job (if any) has finished; returns the last finished job."""
        thread = self._thread
        if thread is not None:
            thread.join(timeout)
            if thread.is_alive():
                raise TimeoutError(f"job still running after {timeout} s")
        return self.last


def _describe(exc: BaseException) -> str:
    if isinstance(exc, (InputError, Unavailable)):
        return str(exc)
    return f"internal failure ({type(exc).__name__}: {exc})"
