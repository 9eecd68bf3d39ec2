"""Sections measured by another scanner, as a CSV file: one angle column and one radius column per level.

The header names the units, so that no number is guessed::

    theta_rad,R_mm_depth_15.0mm,R_mm_depth_18.3mm,R_mm_depth_21.7mm,R_mm_depth_25.0mm
    -3.15,99.88,101.08,102.40,103.61
    ...

* the first column is the polar angle about the pedestal axis: ``theta_rad``, ``phi_rad``, ``theta_deg`` or
  ``phi_deg``;
* every other column is one level's polar radius, ``R_<unit>_depth_<depth><unit>`` with unit ``mm`` or ``m``:
  the radius and the level's depth below the pedestal top (the kezif/fabric drape scanner's export, the
  project's one real section data set, is written this way);
* an empty cell or ``nan`` is an angle the scanner did not see at that level (a gap).
"""

from __future__ import annotations

import csv
import math
import re
from pathlib import Path

import numpy as np

from scanner_io.errors import InputError
from scanner_io.sections import Section

ANGLE_COLUMNS = {"theta_rad": 1.0, "phi_rad": 1.0, "theta_deg": math.pi / 180, "phi_deg": math.pi / 180}
LEVEL_COLUMN = re.compile(r"^R_(mm|m)_depth_([0-9]*\.?[0-9]+)(mm|m)$", re.IGNORECASE)
TO_METRES = {"mm": 1e-3, "m": 1.0}


def read_sections_csv(path: str | Path) -> list[Section]:
    """One :class:`Section` per level column of ``path`` (format above), top level first; InputError names
    what is wrong (header, units, numbers, too few angles)."""
    path = Path(path)
    try:
        with open(path, newline="") as handle:
            rows = list(csv.reader(handle))
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read sections CSV {path}: {getattr(exc, 'strerror', None) or exc}") from None
    rows = [r for r in rows if any(cell.strip() for cell in r)]
    if not rows:
        raise InputError(f"{path}: empty file; a sections CSV starts with a header like "
                         f"'theta_rad,R_mm_depth_15.0mm,...'")
    header = [cell.strip() for cell in rows[0]]
    angle = header[0].lower()
    if angle not in ANGLE_COLUMNS:
        raise InputError(f"{path}: the first column must be the angle ({', '.join(ANGLE_COLUMNS)}), got {header[0]!r}")
    levels = []
    for name in header[1:]:
        m = LEVEL_COLUMN.match(name)
        if not m:
            raise InputError(f"{path}: column {name!r} is not a level; name it like 'R_mm_depth_15.0mm' (radius unit, "
                             f"then the depth below the pedestal top with its unit)")
        depth = float(m.group(2)) * TO_METRES[m.group(3).lower()]
        if depth <= 0:
            raise InputError(f"{path}: column {name!r}: a level's depth below the pedestal top must be > 0")
        levels.append((depth, TO_METRES[m.group(1).lower()]))
    if not levels:
        raise InputError(f"{path}: no level columns after {header[0]!r}")
    short = next((k for k, r in enumerate(rows[1:], start=2) if len(r) != len(header)), None)
    if short is not None:
        raise InputError(f"{path}: row {short} has {len(rows[short - 1])} cells; every row needs {len(header)}, "
                         f"like the header")
    try:
        values = np.array([[float(c) if c.strip() and c.strip().lower() != "nan" else np.nan for c in r]
                           for r in rows[1:]], dtype=float)
    except ValueError as exc:
        raise InputError(f"{path}: not a number in the data ({exc})") from None
    if len(values) == 0:
        raise InputError(f"{path}: a header but no data rows")
    phi = values[:, 0] * ANGLE_COLUMNS[angle]
    if not np.all(np.isfinite(phi)):
        raise InputError(f"{path}: every row needs its angle")
    sections = []
    for k, (depth, unit) in enumerate(levels):
        r = values[:, k + 1] * unit
        seen = np.isfinite(r)
        if np.any(r[seen] <= 0):
            raise InputError(f"{path}: column {header[k + 1]!r} has radii <= 0")
        if seen.sum() < 8:
            raise InputError(f"{path}: column {header[k + 1]!r} has {int(seen.sum())} radii; a level needs at least 8")
        sections.append(Section.from_polar(-depth, np.mod(phi[seen], 2 * math.pi), r[seen]))
    return sorted(sections, key=lambda s: -s.z)
