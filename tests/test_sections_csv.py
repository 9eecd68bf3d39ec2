"""Sections from another scanner as a CSV INPUT (scanner_io.sectionscsv): the kezif drape, and bad files."""

from __future__ import annotations

import json

import pytest

from scanner_io.errors import InputError
from scanner_io.sectionscsv import read_sections_csv
from workbench.cli import main


def test_kezif_csv_measures_from_the_command_line(shared_data, capsys):
    assert main(["measure", str(shared_data / "kezif_sections.csv"), "--json", "-"]) == 0
    cap = json.loads(capsys.readouterr().out)["captures"][0]
    assert cap["nodes"] == 6  # the data's own count
    assert cap["shadow_area_mm2"] == pytest.approx(49681, rel=0.03)  # its reported shadow area
    assert [round(lv["z_m"], 4) for lv in cap["levels"]] == [-0.015, -0.0183, -0.0217, -0.025]


def test_units_come_from_the_header(tmp_path):
    path = tmp_path / "s.csv"
    rows = ["phi_deg,R_m_depth_2.0mm,R_mm_depth_0.03m"] + [f"{k * 10},0.11,{120 + (k % 3)}" for k in range(36)]
    path.write_text("\n".join(rows) + "\n")
    top, low = read_sections_csv(path)
    assert top.z == pytest.approx(-0.002) and low.z == pytest.approx(-0.03)
    assert top.r.max() == pytest.approx(0.11) and low.r.max() == pytest.approx(0.122)
    assert top.phi.max() == pytest.approx(350 * 3.141592653589793 / 180)


@pytest.mark.parametrize("text, words", [
    ("", "empty file"),
    ("angle,R_mm_depth_15mm\n1,100\n", "first column must be the angle"),
    ("theta_rad,R_depth_15\n1,100\n", "is not a level"),
    ("theta_rad,R_mm_depth_15mm\n1,abc\n", "not a number"),
    ("theta_rad,R_mm_depth_15mm\n1,100\n2\n", "row 3 has 1 cells"),
    ("theta_rad,R_mm_depth_15mm\n", "no data rows"),
    ("theta_rad,R_mm_depth_15mm\n" + "".join(f"{k},100\n" for k in range(5)), "at least 8"),
    ("theta_rad,R_mm_depth_15mm\n" + "".join(f"{k},-1\n" for k in range(9)), "<= 0"),
])
def test_bad_sections_csv_says_what_is_wrong(tmp_path, text, words):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(InputError, match=words):
        read_sections_csv(path)


def test_bad_sections_csv_is_a_one_line_error(tmp_path, capsys):
    path = tmp_path / "bad.csv"
    path.write_text("angle,R\n1,2\n")
    assert main(["measure", str(path), "--json", "-"]) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(err) == 1 and err[0].startswith("error: ") and "first column" in err[0]
