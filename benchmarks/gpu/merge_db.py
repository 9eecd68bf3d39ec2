"""Merge expert databases built in parallel (one per part of a plan) into one SQLite file.

    python benchmarks/gpu/merge_db.py OUT.sqlite PART.sqlite [PART.sqlite ...]

Every part must have been built from the same plan (same levels, order, spacing): the meta rows must agree.
"""

from __future__ import annotations

import shutil
import sqlite3
import sys


def merge(out: str, parts: list[str]) -> int:
    shutil.copyfile(parts[0], out)
    con = sqlite3.connect(out)
    meta = dict(con.execute("SELECT key, value FROM meta"))
    columns = [r[1] for r in con.execute("PRAGMA table_info(simulations)") if r[1] != "id"]
    cols = ", ".join(columns)
    for part in parts[1:]:
        con.execute("ATTACH DATABASE ? AS part", (part,))
        other = dict(con.execute("SELECT key, value FROM part.meta"))
        if other != meta:
            raise SystemExit(f"{part} was built with other settings than {parts[0]}: {other} vs {meta}")
        con.execute(f"INSERT INTO simulations ({cols}) SELECT {cols} FROM part.simulations ORDER BY id")
        con.commit()
        con.execute("DETACH DATABASE part")
    n = con.execute("SELECT COUNT(*) FROM simulations").fetchone()[0]
    con.execute("VACUUM")
    con.close()
    return n


if __name__ == "__main__":
    if len(sys.argv) < 3:
        raise SystemExit(__doc__)
    print(f"{merge(sys.argv[1], sys.argv[2:])} drapes in {sys.argv[1]}")
