"""The expert database: stored simulations in SQLite, and the two start-point lookups.

One row per simulated drape: the parameters (JSON, SI), the seed, DC, node count, the Eq. 10 features and
the per-level Fourier coefficients (an npz blob: ``z`` (L,), ``a`` (L, n+1), ``b`` (L, n+1)). The file is
a plain SQLite database, so other tools can read it with any SQLite client.

Lookups:

* :meth:`ExpertDatabase.lookup_eq10`: the paper's norm (Eq. 10) over (node count, r_max, r_min).
* :meth:`ExpertDatabase.lookup_knn`: nearest neighbours in a rotation-invariant feature space (the mean
  radius and the harmonic amplitudes of every level, in mm), which uses the whole shape rather than three
  numbers.
"""

from __future__ import annotations

import io
import json
import sqlite3
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from scanner_io.errors import InputError
from sim.fitting.features import Eq10Features, eq10_features, eq10_norm
from sim.fitting.objective import level_coefficients

SCHEMA_VERSION = 1
DEFAULT_DATABASE = Path(__file__).resolve().parents[2] / "assets" / "expert_db.sqlite"

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS simulations (
    id INTEGER PRIMARY KEY,
    params TEXT NOT NULL,          -- JSON, SI units
    bending_length_m REAL NOT NULL,
    seed INTEGER NOT NULL,
    dc_percent REAL NOT NULL,
    nodes INTEGER NOT NULL,
    r_max_m REAL NOT NULL,
    r_min_m REAL NOT NULL,
    converged INTEGER NOT NULL,
    levels BLOB NOT NULL           -- npz: z (L,), a (L, n+1), b (L, n+1)
);
CREATE INDEX IF NOT EXISTS simulations_nodes ON simulations (nodes);
"""


def _pack_levels(levels: Sequence[dict]) -> bytes:
    order = max(len(level["a"]) for level in levels) - 1
    a = np.zeros((len(levels), order + 1))
    b = np.zeros((len(levels), order + 1))
    for k, level in enumerate(levels):
        a[k, : len(level["a"])] = level["a"]
        b[k, : len(level["b"])] = level["b"]
    buffer = io.BytesIO()
    np.savez_compressed(buffer, z=np.array([float(l["z_m"]) for l in levels]), a=a, b=b)
    return buffer.getvalue()


def _unpack_levels(blob: bytes) -> list[dict]:
    with np.load(io.BytesIO(blob)) as data:
        return [{"z_m": float(z), "a": a.tolist(), "b": b.tolist()} for z, a, b in zip(data["z"], data["a"], data["b"])]


def shape_descriptor(levels: Sequence[dict], order: int = 15) -> np.ndarray:
    """Rotation- and reflection-invariant descriptor of a drape (mm): per level a0/2 and |c_1..c_order|."""
    half_a0, c = level_coefficients(levels, order)
    return np.concatenate([half_a0[:, None], np.abs(c)], axis=1).ravel() * 1000.0


@dataclass(frozen=True)
class StoredDrape:
    id: int
    params: dict
    seed: int
    dc_percent: float
    nodes: int
    features: Eq10Features
    levels: list[dict]


SQLITE_HEADER = b"SQLite format 3\x00"


def _check_sqlite_header(path: Path) -> None:
    """InputError unless ``path`` starts like an SQLite file. SQLite takes an empty file for an empty
    database and the schema statements below then wrote into it: ``fit --db`` or ``db info`` given an empty
    file of the user's turned it into a database."""
    try:
        with open(path, "rb") as handle:
            head = handle.read(len(SQLITE_HEADER))
    except OSError as exc:
        raise InputError(f"cannot read expert database {path}: {exc.strerror or exc}") from None
    if head != SQLITE_HEADER:
        what = "an empty file" if not head else "not an SQLite file"
        raise InputError(f"{path} is not a readable expert database ({what}); build one with 'workbench db build'")


class ExpertDatabase:
    """A SQLite file of stored simulations. Use as a context manager, or call :meth:`close`."""

    def __init__(self, path: str | Path, create: bool = False):
        self.path = Path(path)
        if not create and not self.path.is_file():
            raise InputError(f"expert database {self.path} does not exist; build it with 'workbench db build'")
        if not create:
            _check_sqlite_header(self.path)
        try:
            # a generous lock timeout, and the schema statements committed at once: an uncommitted INSERT kept
            # a write lock on the file for as long as the connection lived, so a second `workbench fit`
            # opening the shipped database meanwhile failed with "database is locked"
            self._db = sqlite3.connect(self.path, timeout=60.0)
            self._db.executescript(_SCHEMA)
            with self._db:
                self._db.execute("INSERT OR IGNORE INTO meta VALUES ('schema_version', ?)", (str(SCHEMA_VERSION),))
        except sqlite3.DatabaseError as exc:
            if create and isinstance(exc, sqlite3.OperationalError):
                # "unable to open database file", "attempt to write a readonly database": the database is an
                # output here (db build/ingest), and the folder or file takes no write
                raise InputError(f"cannot write expert database {self.path} ({exc})") from None
            raise InputError(f"{self.path} is not a readable expert database ({exc})") from None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self) -> None:
        self._db.close()

    def set_meta(self, key: str, value) -> None:
        with self._db:
            self._db.execute("INSERT OR REPLACE INTO meta VALUES (?, ?)", (key, json.dumps(value)))

    def meta(self) -> dict:
        return {k: json.loads(v) if k != "schema_version" else int(v)
                for k, v in self._db.execute("SELECT key, value FROM meta")}

    def add(self, params: dict, seed: int, measurement: dict, converged: bool = True) -> int:
        """Store one simulated drape. ``measurement`` is a capture dict from ``workbench measure``."""
        levels = measurement["levels"]
        features = eq10_features(measurement["nodes"], levels)
        with self._db:
            cursor = self._db.execute(
                "INSERT INTO simulations (params, bending_length_m, seed, dc_percent, nodes, r_max_m, r_min_m,"
                " converged, levels) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (json.dumps(params, sort_keys=True), float(params["bending_length_m"]), int(seed),
                 float(measurement["dc_percent"]), int(measurement["nodes"]), features.r_max_m,
                 features.r_min_m, int(bool(converged)), _pack_levels(levels)),
            )
        return int(cursor.lastrowid)

    def add_many(self, rows: Iterable[tuple[dict, int, dict, bool]]) -> int:
        return sum(1 for params, seed, measurement, converged in rows if self.add(params, seed, measurement, converged))

    def __len__(self) -> int:
        return int(self._db.execute("SELECT COUNT(*) FROM simulations").fetchone()[0])

    def _rows(self, where: str = "", args: tuple = ()) -> list[StoredDrape]:
        query = ("SELECT id, params, seed, dc_percent, nodes, r_max_m, r_min_m, levels FROM simulations "
                 f"WHERE converged = 1 {where} ORDER BY id")
        return [StoredDrape(i, json.loads(p), s, dc, n, Eq10Features(n, rmax, rmin), _unpack_levels(blob))
                for i, p, s, dc, n, rmax, rmin, blob in self._db.execute(query, args)]

    def drapes(self) -> list[StoredDrape]:
        return self._rows()

    def lookup_eq10(self, nodes: int, levels: Sequence[dict], k: int = 1) -> list[StoredDrape]:
        """The k stored drapes closest by the paper's Eq. 10 norm."""
        rows = self._require_rows()
        features = eq10_features(nodes, levels)
        norm = eq10_norm(features, np.array([r.features.as_array() for r in rows]))
        return [rows[i] for i in np.argsort(norm, kind="stable")[:k]]

    def lookup_knn(self, levels: Sequence[dict], k: int = 1, order: int = 15) -> list[StoredDrape]:
        """The k stored drapes nearest in the rotation-invariant shape descriptor (Euclidean, mm).

        Only stored drapes sliced at the same levels are comparable; the measured levels must match the
        database's (``workbench db build`` records them in ``meta['levels_z_m']``).
        """
        rows = self._require_rows()
        target = shape_descriptor(levels, order)
        candidates = [r for r in rows if len(r.levels) == len(levels)]
        if not candidates:
            raise InputError(f"no stored drape has {len(levels)} levels; slice the measurement at the "
                             "database's levels (see 'workbench db info')")
        descriptors = np.array([shape_descriptor(r.levels, order) for r in candidates])
        distance = np.linalg.norm(descriptors - target, axis=1)
        return [candidates[i] for i in np.argsort(distance, kind="stable")[:k]]

    def _require_rows(self) -> list[StoredDrape]:
        rows = self._rows()
        if not rows:
            raise InputError(f"expert database {self.path} holds no converged simulations")
        return rows


def model_mismatch(meta: dict) -> str | None:
    """Why the database's drapes may come from another simulator than this code's defaults, or None.

    ``workbench db build`` records the discrete-model choices it simulated with (``meta['model']``,
    :func:`sim.params.model_settings`); a database without them was built before they were recorded."""
    from sim.params import model_settings

    here = model_settings()
    stored = meta.get("model")
    if stored is None:
        return ("the database does not record its simulator model (built before models were recorded); if it was "
                f"built with another model than this code's {here}, its start points are biased: rebuild it with "
                "`workbench db build`")
    if stored != here:
        return (f"the database was simulated with the model {stored}, this code simulates with {here}: its start "
                "points come from another simulator; rebuild it with `workbench db build`")
    return None


def database_summary(path: str | Path) -> dict:
    """What ``workbench db info`` prints: size, build settings and the parameter ranges covered."""
    with ExpertDatabase(path) as db:
        rows = db.drapes()
        meta = db.meta()
        n_all = len(db)
    out = {"database": str(path), "drapes": n_all, "converged": len(rows), "meta": meta,
           "size_bytes": Path(path).stat().st_size}
    if rows:
        c = np.array([r.params["bending_length_m"] for r in rows])
        ratio = np.array([r.params.get("bending_ratio", 1.0) for r in rows])
        soft = np.array([r.params.get("softening", 0.0) for r in rows])
        dc = np.array([r.dc_percent for r in rows])
        nodes = np.array([r.nodes for r in rows])
        out.update({
            "parameter_sets": len({json.dumps(r.params, sort_keys=True) for r in rows}),
            "bending_length_m": {"min": float(c.min()), "max": float(c.max())},
            "bending_ratio": {"min": float(ratio.min()), "max": float(ratio.max())},
            "softening": {"min": float(soft.min()), "max": float(soft.max()),
                          "nonzero": int(np.count_nonzero(soft))},
            "dc_percent": {"min": float(dc.min()), "max": float(dc.max())},
            "nodes_counts": {str(k): int(v) for k, v in zip(*np.unique(nodes, return_counts=True))},
        })
    return out
