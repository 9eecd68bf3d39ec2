"""The catalogue of scans: one SQLite file indexing every scan folder.

The scan folder (its scan.json) is the record of truth; the catalogue mirrors it so that the GUI and the
command line can list and search scans without opening every folder. :meth:`Catalogue.sync` rebuilds a
scan's rows from its folder, so a catalogue that missed an update (a killed process) is repaired by the
next run. SQLite runs in WAL mode with a busy timeout, so a reader (the GUI) and the runner can share it.

Tables::

    scans(id PRIMARY KEY, path, sample, created, updated, status, rig, frame, levels_total,
          levels_captured, metrics_json)
    levels(scan_id, idx, z_m, status, captured_at, PRIMARY KEY (scan_id, idx))
"""

from __future__ import annotations

import json
import os
import sqlite3
from dataclasses import dataclass
from pathlib import Path

from scanner_io import scanfolder

ENV = "WORKBENCH_CATALOGUE"

SCHEMA = """
CREATE TABLE IF NOT EXISTS scans (
    id TEXT PRIMARY KEY, path TEXT NOT NULL, sample TEXT, created TEXT, updated TEXT, status TEXT,
    rig TEXT, frame TEXT, levels_total INTEGER, levels_captured INTEGER, metrics_json TEXT);
CREATE TABLE IF NOT EXISTS levels (
    scan_id TEXT NOT NULL REFERENCES scans(id) ON DELETE CASCADE, idx INTEGER NOT NULL, z_m REAL,
    status TEXT, captured_at TEXT, PRIMARY KEY (scan_id, idx));
CREATE INDEX IF NOT EXISTS scans_sample ON scans(sample);
"""


def default_path() -> Path:
    """``$WORKBENCH_CATALOGUE`` or ``~/.local/share/drape-workbench/catalogue.sqlite``."""
    env = os.environ.get(ENV)
    if env:
        return Path(env).expanduser()
    base = Path(os.environ.get("XDG_DATA_HOME", Path.home() / ".local" / "share"))
    return base / "drape-workbench" / "catalogue.sqlite"


@dataclass(frozen=True)
class ScanEntry:
    """One catalogue row, as the GUI lists it."""

    id: str
    path: str
    sample: str | None
    created: str | None
    status: str | None
    levels_captured: int
    levels_total: int

    @property
    def label(self) -> str:
        return (f"{self.sample or '?'} {self.created or ''} ({self.status}, "
                f"{self.levels_captured}/{self.levels_total} levels)")


class Catalogue:
    def __init__(self, path: str | os.PathLike | None = None):
        self.path = Path(path) if path is not None else default_path()
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._db = sqlite3.connect(self.path, timeout=30.0)
        self._db.row_factory = sqlite3.Row
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.execute("PRAGMA foreign_keys=ON")
        self._db.executescript(SCHEMA)
        self._db.commit()

    def close(self) -> None:
        self._db.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def record(self, scan_dir: str | os.PathLike, record: dict, metrics: dict | None = None) -> None:
        """Insert or update one scan and its levels from a scan.json record, in one transaction."""
        levels = record.get("levels", [])
        captured = sum(1 for lv in levels if lv.get("status") == scanfolder.LEVEL_CAPTURED)
        frame = record.get("frame", {})
        with self._db:
            self._db.execute(
                """INSERT INTO scans (id, path, sample, created, updated, status, rig, frame, levels_total,
                                      levels_captured, metrics_json)
                   VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)
                   ON CONFLICT(id) DO UPDATE SET path=excluded.path, sample=excluded.sample,
                       updated=excluded.updated, status=excluded.status, rig=excluded.rig, frame=excluded.frame,
                       levels_total=excluded.levels_total, levels_captured=excluded.levels_captured,
                       metrics_json=COALESCE(excluded.metrics_json, scans.metrics_json)""",
                (record["id"], str(Path(scan_dir).resolve()), record.get("sample", {}).get("name"),
                 record.get("created"), record.get("updated"), record.get("status"),
                 record.get("rig", {}).get("name"), f"{frame.get('kind')}:{frame.get('port')}", len(levels),
                 captured, json.dumps(metrics) if metrics is not None else None))
            self._db.executemany(
                """INSERT INTO levels (scan_id, idx, z_m, status, captured_at) VALUES (?, ?, ?, ?, ?)
                   ON CONFLICT(scan_id, idx) DO UPDATE SET z_m=excluded.z_m, status=excluded.status,
                       captured_at=excluded.captured_at""",
                [(record["id"], int(lv["index"]), float(lv["z_m"]), lv.get("status"), lv.get("captured_at"))
                 for lv in levels])

    def sync(self, scan_dir: str | os.PathLike) -> dict:
        """Re-read a scan folder and mirror it (metrics.json too, if the scan was processed)."""
        record = scanfolder.read_scan_json(scan_dir)
        metrics = None
        metrics_path = Path(scan_dir) / scanfolder.METRICS_JSON
        if metrics_path.is_file():
            try:
                metrics = json.loads(metrics_path.read_text())
            except ValueError:
                metrics = None
        self.record(scan_dir, record, metrics)
        return record

    def get(self, scan_id: str) -> dict | None:
        row = self._db.execute("SELECT * FROM scans WHERE id = ?", (scan_id,)).fetchone()
        if row is None:
            return None
        out = dict(row)
        out["metrics"] = json.loads(out.pop("metrics_json")) if out.get("metrics_json") else None
        out["levels"] = [dict(r) for r in self._db.execute(
            "SELECT idx, z_m, status, captured_at FROM levels WHERE scan_id = ? ORDER BY idx", (scan_id,))]
        return out

    def scans(self, sample: str | None = None) -> list[dict]:
        """All scans, newest first (optionally of one sample), without their levels."""
        query = "SELECT id, path, sample, created, updated, status, levels_total, levels_captured FROM scans"
        args: tuple = ()
        if sample is not None:
            query += " WHERE sample = ?"
            args = (sample,)
        return [dict(r) for r in self._db.execute(query + " ORDER BY created DESC", args)]

    def list_scans(self, sample: str | None = None) -> list[ScanEntry]:
        """:meth:`scans` as :class:`ScanEntry` objects (``id``, ``path``, ``label``, ...)."""
        return [ScanEntry(r["id"], r["path"], r["sample"], r["created"], r["status"], r["levels_captured"] or 0,
                          r["levels_total"] or 0) for r in self.scans(sample)]

    def remove(self, scan_id: str) -> None:
        with self._db:
            self._db.execute("DELETE FROM scans WHERE id = ?", (scan_id,))
